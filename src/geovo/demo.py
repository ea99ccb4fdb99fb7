"""`make demo`: the whole product on an embedded synthetic drive, no download needed.

1. `geovo simulate drive`: a rendered stereo drive through a synthetic street with
   jittered 25 Hz frame times and a 1 Hz GPX log whose clock hides a random offset;
2. `geovo run`: geovo's own stereo VO on the rendered images (every 3rd frame);
3. `geovo evaluate`: recover the offset, align, score; print recovered vs true
   offset and leave report.html with all figures.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from geovo.errors import GeovoError

OUT = Path("results") / "demo"
FRAME_STEP = 3


def _progress(console: Console) -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=console)


def run_demo(out: Path = OUT, console: Console | None = None) -> dict:
    from geovo.commands.evaluate import print_summary
    from geovo.config import EvaluateConfig
    from geovo.report.evaluation_output import evaluate_files
    from geovo.sim.config import DriveConfig
    from geovo.sim.drive import generate_drive
    from geovo.vo.config import VOConfig
    from geovo.vo.pipeline import run_to_dir

    console = console or Console()
    t0 = time.perf_counter()
    drive_dir, vo_dir, eval_dir = out / "drive", out / "vo", out / "evaluation"
    from geovo.commands.evaluate import EVALUATE_FILES
    from geovo.commands.simulate import DRIVE_FILES
    from geovo.io.atomic import check_out_dir, replace_dir

    # Each stage's folder is owned and swapped in whole like the commands' (a rerun of the
    # demo replaces its own folders, never anything else).
    check_out_dir(drive_dir, DRIVE_FILES, "geovo simulate drive")
    check_out_dir(eval_dir, EVALUATE_FILES, "geovo evaluate")
    with _progress(console) as prog, replace_dir(drive_dir, "geovo simulate drive") as tmp:
        task = prog.add_task("1/3 simulate drive (render stereo)", total=None)
        info = generate_drive(tmp, DriveConfig(keyframe_step=FRAME_STEP),
                              on_frame=lambda i, n: prog.update(task, completed=i, total=n))
    files = {k: drive_dir / Path(v).relative_to(tmp) for k, v in info.files.items()}
    console.print(f"  {info.n_frames} frames in {drive_dir}/ (truth in truth.json)")

    with _progress(console) as prog:
        task = prog.add_task("2/3 geovo run (stereo VO)", total=None)
        summary = run_to_dir(
            drive_dir, vo_dir, VOConfig(frame_step=FRAME_STEP),
            progress=lambda i, n: prog.update(task, completed=i, total=n),
        )
    console.print(f"  {summary.get('frames')} key-frames, {summary.get('failures')} failed, "
                  f"median {summary.get('median_ms_per_frame', float('nan')):.1f} ms/frame")

    with console.status("3/3 geovo evaluate (sync, align, score, report)"), \
            replace_dir(eval_dir, "geovo evaluate") as tmp:
        metrics = evaluate_files(vo_dir / "poses_kitti.txt", files["gps"],
                                 files["frame_times"], EvaluateConfig(frame_step=FRAME_STEP),
                                 tmp)
    print_summary(metrics, console, "geovo evaluate on the synthetic drive")
    err_ms = (metrics["offset_s"] - info.offset_s) * 1000.0
    console.print(f"offset: recovered {metrics['offset_s']:.4f} s, true {info.offset_s:.4f} s "
                  f"(error {err_ms:+.1f} ms)")
    console.print(f"alignment rotation: recovered {metrics['align_rotation_deg']:.2f} deg, "
                  f"true {info.rotation_angle_deg:.2f} deg")
    console.print(f"report: {eval_dir / 'report.html'}  ({time.perf_counter() - t0:.0f} s)")
    return metrics


def main() -> int:
    try:
        run_demo()
    except GeovoError as err:
        print(f"geovo demo: error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
