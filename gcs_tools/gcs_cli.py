"""Command line of ``heli-gcs``, the ground-station tool."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point. The ground station is issue 6 (Part 5); until then it says so and exits 2."""
    print("heli-gcs: the ground-station tool is not built yet (see issue 6)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
