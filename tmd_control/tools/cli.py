"""The command-line tools' argument parser: their docstring (usage lines included) and exit codes in --help."""
from __future__ import annotations

import argparse
import sys

#: argparse's own status for a command line it cannot parse (unknown option, missing argument)
BAD_COMMAND_LINE = 2


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose command-line errors exit with a chosen status (argparse's is 2)."""

    def __init__(self, *args, usage_status: int = BAD_COMMAND_LINE, **kwargs):
        super().__init__(*args, **kwargs)
        self.usage_status = usage_status

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(self.usage_status, f"{self.prog}: error: {message}\n")


def exit_status_text(exit_codes: dict[int, str]) -> str:
    """The "exit status" block of a --help: one line per code, in increasing order."""
    return "exit status:\n" + "\n".join(f"  {code:<4d}{meaning}" for code, meaning in sorted(exit_codes.items()))


def parser(prog: str, doc: str, exit_codes: dict[int, str], usage_status: int | None = None) -> argparse.ArgumentParser:
    """An ArgumentParser for tool ``prog``: its whole docstring ``doc`` above the options, its exit codes below.

    ``exit_codes`` maps each status the tool returns to what it means. A command line argparse
    cannot parse exits with ``usage_status``: by default argparse's 2, listed as "bad command
    line" unless the tool gives 2 a meaning of its own, in which case pass the status that
    means "unusable input" (e.g. tmd-design's 1), so that 2 keeps its one meaning.
    """
    status = BAD_COMMAND_LINE if usage_status is None else usage_status
    if usage_status is None and BAD_COMMAND_LINE in exit_codes:
        raise ValueError(f"{prog}: exit status {BAD_COMMAND_LINE} ({exit_codes[BAD_COMMAND_LINE]!r}) is also "
                         f"argparse's for a bad command line: pass usage_status (the tool's 'unusable input' status)")
    codes = dict(exit_codes)
    codes.setdefault(status, "bad command line (unknown option, missing argument)")
    return _Parser(prog=prog, description=doc.strip(), epilog=exit_status_text(codes),
                   formatter_class=argparse.RawDescriptionHelpFormatter, usage_status=status)
