"""tools/cli.py: every CLI tool's --help shows its docstring's usage lines and its exit codes."""
import importlib
import re
import subprocess
import sys

import pytest

from conftest import ROOT
from tmd_control.tools import cli

TOOLS = ["design", "run", "analyze", "replay", "reindex", "tune", "identify", "figures"]


def _returned_codes(module) -> set[int]:
    """The literal statuses main() returns, read from the tool's source (not from the parser under test)."""
    src = open(module.__file__, encoding="utf-8").read()
    main = src[src.index("def main("):]
    codes = {int(c) for c in re.findall(r"^\s+return (\d+)\b", main, flags=re.M)}
    codes |= {int(c) for c in re.findall(r"return (\d+) if .* else (\d+)", main) for c in c}
    return codes


@pytest.mark.parametrize("name", TOOLS)
def test_help_shows_usage_lines_and_every_exit_code(name):
    module = importlib.import_module(f"tmd_control.tools.{name}")
    r = subprocess.run([sys.executable, "-m", f"tmd_control.tools.{name}", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    usage_lines = [ln.strip() for ln in module.__doc__.splitlines() if ln.startswith(f"    tmd-{name}")]
    assert usage_lines, f"tmd-{name}'s docstring has no usage line"
    for ln in usage_lines:
        assert ln in out
    listed = {int(c) for c in re.findall(r"^  (\d+) ", out.split("exit status:")[1], flags=re.M)}
    assert _returned_codes(module) <= listed, (sorted(_returned_codes(module)), sorted(listed))


def test_a_bad_command_line_keeps_the_tools_own_meaning_of_2():
    # tmd-design: 2 is "invalid design"; an unknown option is unusable input (1), as a missing file is
    r = subprocess.run([sys.executable, "-m", "tmd_control.tools.design", "config/controller.yaml",
                        "--no-such-option"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "unrecognized arguments: --no-such-option" in r.stderr
    r = subprocess.run([sys.executable, "-m", "tmd_control.tools.analyze"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "required: bag" in r.stderr.replace("BAG", "bag")


def test_parser_refuses_a_2_that_would_mean_two_things():
    with pytest.raises(ValueError, match="pass usage_status"):
        cli.parser("tmd-x", "tmd-x: a tool.", {0: "ok", 2: "invalid design"})
    ap = cli.parser("tmd-x", "tmd-x: a tool.\n\n    tmd-x FILE\n", {0: "ok", 1: "unusable", 2: "invalid"},
                    usage_status=1)
    text = ap.format_help()
    assert "    tmd-x FILE" in text
    assert text.endswith("exit status:\n  0   ok\n  1   unusable\n  2   invalid\n")
