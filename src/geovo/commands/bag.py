"""ROS bags: list what a bag holds and which topics geovo can use."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(
    rich_markup_mode=None,  # help texts write units as [s], [m], [px]: not markup
    name="bag",
    help=__doc__,
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.command("info")
def info(
    bag: Annotated[Path, typer.Argument(
        help="ROS 1 .bag, ROS 2 .mcap/.db3 file or ROS 2 bag folder.")],
) -> None:
    """Topics with message counts, mean rates and what geovo can use them for."""
    from geovo.io.bag import topic_infos

    console = Console(stderr=True)
    with console.status(f"reading {bag}"):
        topics = topic_infos(bag)
    t = Table(title=f"geovo bag info: {bag}", header_style="bold")
    for col, just in (("topic", "left"), ("type", "left"), ("messages", "right"),
                      ("rate Hz", "right"), ("geovo use", "left")):
        t.add_column(col, justify=just)
    for ti in topics:
        rate = f"{ti.rate_hz:.2f}" if ti.rate_hz == ti.rate_hz else "-"
        t.add_row(ti.topic, ti.msgtype, str(ti.count), rate, ti.use or "-")
    Console(width=160).print(t)
    stereo = [ti.topic for ti in topics if ti.use.startswith("stereo")]
    gps = [ti.topic for ti in topics if ti.use.startswith("GPS")]
    hint = []
    if len(stereo) == 2:
        hint.append("geovo run BAG finds the stereo pair itself")
    elif stereo:
        hint.append("geovo run BAG --left-topic T --right-topic T (more than one pair)")
    if len(gps) == 1:
        hint.append("geovo evaluate --gps BAG finds the GPS topic itself")
    elif gps:
        hint.append("geovo evaluate --gps BAG --gps-topic T")
    Console().print("; ".join(hint) if hint else "no stereo images with camera_info and no GPS")
