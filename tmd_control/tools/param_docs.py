"""Write docs/parameters.md, the parameter tables of tmd_controller and tmd_plant_sim, from the schema.

    python -m tmd_control.tools.param_docs docs/parameters.md

test/test_schema.py checks the file matches what this writes, so the documented defaults,
ranges and choices are the schema's (the ones the nodes declare and the offline tools take).
"""
from __future__ import annotations

import sys

from tmd_control.core.schema import CONTROLLER, NODE, markdown_table
from tmd_plant_sim.rig import PLANT_SIM

HEAD = """# Parameters

Generated from the schema (`tmd_control/core/schema.py`, `tmd_plant_sim/rig.py` `SIM`) by
`python -m tmd_control.tools.param_docs docs/parameters.md`; test/test_schema.py checks that this
file, the nodes' declarations and the offline defaults agree. Do not edit the tables by hand.

- **allowed**: a number's range (inclusive) or a string's choices (any other string is refused, a
  typo too), checked by one function, offline (`tmd-design`, `tmd-replay`, the YAML loaders) and on
  the node (at start and on every set request), with the same message. They are in each
  parameter's descriptor as `additional_constraints`.
- **read-only**: yes = fixed at start; safety = a safety limit, read-only unless
  `safety.allow_runtime: true`; no = may change at run time (the controller derives and validates
  the whole new design first; `tuning.allow_runtime: false` freezes design and limit parameters).
- **required**: no built-in value. The controller's plant and design must be given: a controller
  without them fails configuration with a message naming them.
- **Node names in a parameter file**: a section applies to a node whose full name matches its key.
  The shipped files use `/**/tmd_controller:` (and `/**/tmd_plant_sim:`, `/**/tmd_recorder:`), which
  match the node in any namespace; a bare `tmd_controller:` matches only `/tmd_controller` (the root
  namespace), and `/rig1/tmd_controller:` only that one node.
"""


def render() -> str:
    """The whole of docs/parameters.md."""
    return (HEAD + "\n## tmd_controller\n\n" + markdown_table(NODE + CONTROLLER)
            + "\n\n## tmd_plant_sim\n\n" + markdown_table(PLANT_SIM) + "\n")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0].startswith("-"):
        print("usage: python -m tmd_control.tools.param_docs OUT.md", file=sys.stderr)
        return 1
    with open(argv[0], "w", encoding="utf-8") as f:
        f.write(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
