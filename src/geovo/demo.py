"""`make demo`: the whole product on data that needs no download.

Until the simulator lands this evaluates the real fer-bumble drive when
$GEOVO_DATA has it, and otherwise says how to get data.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def main() -> int:
    root = Path(os.environ.get("GEOVO_DATA", Path(__file__).resolve().parents[3].parent
                               / "shared" / "data"))
    fer = root / "fer-bumble"
    if not (fer / "gps_track.gpx").is_file():
        print(
            f"geovo demo: no data at {fer}. Set GEOVO_DATA to a folder holding fer-bumble/ "
            "(gps_track.gpx, frame_times.txt, vo/*.txt).",
            file=sys.stderr,
        )
        return 1
    from geovo.cli import main as cli_main

    args = [
        "evaluate", "--poses", str(fer / "vo" / "libviso2_lcd_corrected.txt"),
        "--frame-times", str(fer / "frame_times.txt"), "--gps", str(fer / "gps_track.gpx"),
        "--frame-step", "3", "--out", "results/demo",
    ]
    sys.argv = ["geovo", *args]
    cli_main()
    return 0


if __name__ == "__main__":
    sys.exit(main())
