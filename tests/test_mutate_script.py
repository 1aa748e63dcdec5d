"""scripts/mutate.py (``make mutate``): what it hands mutmut, read back by mutmut's own loader.

The mutation runs themselves are opt-in and slow (docs/testing.md); these tests keep the script
honest about what it configures: each key's module, its test selection and its timeout, and the
refusal of options that would make a score meaningless.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
from mutmut import configuration

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "mutate.py"


@pytest.fixture(scope="module")
def mutate():
    spec = importlib.util.spec_from_file_location("mutate_script", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _read_by_mutmut(tmp_path: Path, monkeypatch, table: str):
    """mutmut's configuration as mutmut reads it from a scratch copy whose pyproject ends in ``table``."""
    (tmp_path / "alpha5_planner").mkdir(exist_ok=True)
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "scratch"\nversion = "0"\n' + table)
    monkeypatch.chdir(tmp_path)
    configuration.reset_config()
    try:
        return configuration.config()
    finally:
        configuration.reset_config()


@pytest.mark.parametrize("key", ["collision_paths", "protocol", "streamer"])
def test_mutmut_reads_the_module_tests_and_timeout_of_each_key(mutate, tmp_path, monkeypatch, key):
    cfg = _read_by_mutmut(tmp_path, monkeypatch, mutate.mutmut_config(key))
    module, tests = mutate.MODULES[key]
    assert cfg.only_mutate == [module]
    assert cfg.pytest_add_cli_args_test_selection == tests
    assert "-x" in cfg.pytest_add_cli_args and cfg.use_git_change_detection is False
    # the path checks' looping mutants are cut at 4x their clean run's time; the others at mutmut's 15x
    assert cfg.timeout_multiplier == (4.0 if key == "collision_paths" else 15.0)
    cfg = _read_by_mutmut(tmp_path, monkeypatch, mutate.mutmut_config(key, 60.0))
    assert cfg.timeout_multiplier == 60.0  # a run to be paused


def test_the_default_multiplier_is_mutmuts_own(mutate, tmp_path, monkeypatch):
    table = "".join(line + "\n" for line in mutate.mutmut_config("protocol").splitlines()
                    if not line.startswith("timeout_multiplier"))
    assert _read_by_mutmut(tmp_path, monkeypatch, table).timeout_multiplier == mutate.TIMEOUT_MULTIPLIER


def test_every_key_names_a_module_and_tests_that_exist(mutate):
    for key, (module, tests) in mutate.MODULES.items():
        assert (ROOT / module).is_file(), (key, module)
        for t in tests:
            path, _, name = t.partition("::")
            assert (ROOT / path).is_file(), (key, t)
            if name:
                assert f"def {name}(" in (ROOT / path).read_text(), (key, t)
    assert set(mutate.FUNCTIONS) <= set(mutate.MODULES) and set(mutate.ENV) <= set(mutate.MODULES)
    assert set(mutate.TIMEOUT_MULTIPLIERS) <= set(mutate.MODULES)


@pytest.mark.parametrize("args, says", [
    (["--timeout-multiplier", "0.5", "protocol"], "--timeout-multiplier must be a number of at least 1"),
    (["--timeout-multiplier", "nan", "protocol"], "--timeout-multiplier must be a number of at least 1"),
    (["--max-children", "0", "protocol"], "--max-children must be at least 1, got 0"),
    (["no_such_module"], "unknown module key(s) ['no_such_module']; allowed: protocol, linesearch"),
])
def test_bad_options_are_refused_before_anything_is_copied(args, says, tmp_path):
    r = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and says in r.stderr, r.stderr


def test_list_names_every_key_with_its_module(mutate):
    r = subprocess.run([sys.executable, str(SCRIPT), "--list"], capture_output=True, text=True, check=True)
    lines = r.stdout.splitlines()
    assert len(lines) == len(mutate.MODULES)
    for line, (key, (module, _)) in zip(lines, mutate.MODULES.items()):
        assert line.split()[:2] == [key, module]
