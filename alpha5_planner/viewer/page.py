"""The static page: the recorded meshcat scene as one standalone HTML file (no server), its decoder
(for tests), and the notebook cell.
"""

from __future__ import annotations

import base64
from pathlib import Path


_HTML = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{margin: 0;}} #meshcat-pane {{width: 100vw; height: 100vh; overflow: hidden;}}
#alpha5-legend {{position: absolute; left: 8px; bottom: 8px; background: rgba(255, 255, 255, 0.85); color: #222;
  font: 12px sans-serif; padding: 6px 8px; border-radius: 4px; max-height: 45vh; overflow-y: auto;}}
#alpha5-legend span {{display: inline-block; width: 10px; height: 10px; margin-right: 5px; border: 1px solid #555;}}</style>
</head>
<body>
<div id="meshcat-pane"></div>
{legend}
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
function alpha5_cmd(b64) {{
  var s = atob(b64), a = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
  viewer.handle_command_bytearray(a);
}}
{commands}
</script>
</body>
</html>
"""


def _command_js(packed: bytes) -> str:
    return 'alpha5_cmd("' + base64.b64encode(packed).decode("ascii") + '");\n'


def decode_static_commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a page from :meth:`Viewer.static_html` (for tests)."""
    import re

    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(m)) for m in re.findall(r'alpha5_cmd\("([A-Za-z0-9+/=]+)"\)', html)]


class StaticPage:
    """The recorded scene as a standalone page, and in a notebook (mixed into :class:`~.core.Viewer`)."""

    def static_html(self, title: str = "alpha5_planner") -> str:
        """A standalone HTML page of everything drawn (the animation included).

        Built from the viewer's own record, so it needs no server; open it in any browser.
        """
        import os

        js = Path(os.path.dirname(self._mc.__file__)) / "viewer" / "dist" / "main.min.js"
        cmds = []
        paths = list(dict.fromkeys([*self._rec_props, *self._rec_objects, *self._rec_transforms]))
        for p in paths:  # object, then its properties, then its transform (as meshcat's server)
            if p in self._rec_objects:
                cmds.append(_command_js(self._rec_objects[p]))
            for packed in self._rec_props.get(p, {}).values():
                cmds.append(_command_js(packed))
            if p in self._rec_transforms:
                cmds.append(_command_js(self._rec_transforms[p]))
        if self._rec_animation is not None:
            cmds.append(_command_js(self._rec_animation))
        import html as _html

        return _HTML.format(title=_html.escape(title), mainjs=js.read_text(), commands="".join(cmds), legend=self._legend_html())

    def _legend_html(self) -> str:
        """The obstacles' names, kinds and colours as a corner legend of the page (empty without obstacles)."""
        import html as _html

        rows = [f'<div title="{_html.escape(kind)} {_html.escape(name)}"><span style="background: #{color:06x}"></span>'
                f"{_html.escape(name)} <i>({_html.escape(kind)})</i></div>" for name, kind, color in self.legend() + self.task_legend()]
        return f'<div id="alpha5-legend"><b>obstacles</b>{"".join(rows)}</div>' if rows else ""

    def save_html(self, path, title: str = "alpha5_planner") -> Path:
        """Write :meth:`static_html` to ``path``; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.static_html(title), encoding="utf-8")
        return path

    def render_static(self, height: int = 400):
        """The static page in a notebook cell (an interactive 3D snapshot; works with a remote
        kernel and without a server)."""
        from IPython.display import HTML

        doc = self.static_html().replace("&", "&amp;").replace('"', "&quot;")
        return HTML(
            f'<div style="height: {int(height)}px; width: 100%; overflow-x: auto; overflow-y: hidden; resize: both">'
            f'<iframe srcdoc="{doc}" style="width: 100%; height: 100%; border: none"></iframe></div>'
        )

    def jupyter_cell(self, height: int = 400):
        """The live viewer in a notebook cell (the last expression of the cell).

        Without a server (``server=False``) this is :meth:`render_static`.
        """
        if self._window is None:
            return self.render_static(height)
        from IPython.display import HTML

        return HTML(
            f'<div style="height: {int(height)}px; width: 100%; overflow-x: auto; overflow-y: hidden; resize: both">'
            f'<iframe src="{self.url()}" style="width: 100%; height: 100%; border: none"></iframe></div>'
        )
