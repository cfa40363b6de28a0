"""Command line of ``heli-fcs``, the per-vehicle flight-controller process."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point. The service itself is issue 4 (Part 3); until then it says so and exits 2."""
    print("heli-fcs: the flight-controller service is not built yet (see issue 4); "
          "run the method in-process with `heli-fleet sim`", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
