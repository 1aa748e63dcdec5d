"""The escape check: roll the command and fixed candidate velocities forward, keep the side the arm can get out on.

While a moving obstacle is within :data:`~.options.ESCAPE_RANGE` of the arm, the filtered command
and the candidates of :func:`~.safety_filter.escape_candidates` are rolled forward
(acceleration-limited ramp, then held; obstacles on their straight lines) over
:data:`~.options.ESCAPE_TIMES`; if the command's rollout comes within ``margin +``
:data:`~.options.ESCAPE_BUFFER`, the candidate with the best rollout clearance is filtered (hard
rows) instead. :class:`EscapeCheck` is mixed into :class:`~.controller.ReactiveController` and
uses its state (the prediction scene ``_pred_scene``/``_pred_cm``, the obstacle lines, the limits).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .. import params as P
from .options import ESCAPE_BUFFER, ESCAPE_RANGE, ESCAPE_TIMES
from .safety_filter import Constraints, FilterResult, safety_filter


class EscapeCheck:
    """The escape check of the reactive controller (a mixin of :class:`~.controller.ReactiveController`)."""

    def rollout_clearance(self, t: float, q: np.ndarray, cands: np.ndarray) -> np.ndarray:
        """Smallest obstacle clearance [m] of each candidate velocity (C, 4) held from now on.

        The arm ramps from its present command to the candidate at its acceleration limits, then
        holds it (joints clipped at their limits); every obstacle follows its straight line (a
        scene's motion stops at its ``until``). Sampled at :data:`ESCAPE_TIMES`.
        """
        cm, sc = self._pred_cm, self._pred_scene
        v0 = self.qd_prev
        dv = cands - v0
        a = self.a_lim
        tr = np.abs(dv) / a
        from_source = set(self._prev_pos)
        now = {n: self.scene.pose(n)[0] for n in self._pred_names}
        worst = np.full(len(cands), math.inf)
        for tau in ESCAPE_TIMES:
            for n in self._pred_names:
                ob = self.scene.obstacle(n)
                v = self.velocities.get(n)
                if ob.moving and n not in from_source:
                    p = ob.position_at(t + tau)
                elif v is not None:
                    p = now[n] + tau * v
                else:
                    p = now[n]
                sc.move(n, p)
            tt = np.minimum(tau, tr)
            Q = np.clip(q + cands * tau - dv * tt + 0.5 * np.sign(dv) * a * tt * tt, self.robot.q_min, self.robot.q_max)
            for i in range(len(cands)):
                worst[i] = min(worst[i], cm.min_distance(Q[i]))
        return worst

    def _escape_step(self, t: float, q: np.ndarray, qd_des: np.ndarray, c: Constraints, fr: FilterResult,
                     clearance: float) -> FilterResult:
        """The escape check (see :class:`ReactiveOptions` ``escape``): the filter's result or a better escape."""
        o = self.options
        if self._pred_cm is None or not self._sweep_line or clearance > ESCAPE_RANGE:
            self._escape = None
            return fr
        target = o.margin + ESCAPE_BUFFER
        extra = [fr.qd, np.clip(qd_des, -self.v_lim, self.v_lim)]
        if self._escape is not None:
            extra.append(self._escape)
        cands = np.vstack([np.array(extra), self._escape_base])
        w = self.rollout_clearance(t, q, cands)
        if w[0] >= target:
            self._escape = None
            return fr
        score = np.minimum(w, target)
        if self._escape is not None:
            score[2] += 0.002  # keep to an escape once chosen (no chattering between near-equal ones)
        best = int(np.argmax(score))
        ok = np.flatnonzero(score >= target)
        if len(ok):  # several are safe enough: the one nearest the field's wish
            best = int(ok[np.argmin(np.linalg.norm(cands[ok] - qd_des, axis=1))])
        if best == 0 or score[best] <= score[0] + 1e-3:
            self._escape = None
            return fr
        hard = replace(c, G_soft=np.zeros((0, P.NQ)), h_soft=np.zeros(0), tau_soft=np.zeros(0))
        fr2 = safety_filter(cands[best], hard, o.soft_weight)
        if fr2.hold:
            self._escape = None
            return fr
        self._escape = cands[best].copy()
        self.escapes += 1
        return replace(fr2, limited=True)
