"""Small building blocks for self-contained HTML reports (figures embedded as base64 PNG)."""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Iterable, Mapping

from matplotlib.figure import Figure

STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;
text-align:right;font-variant-numeric:tabular-nums}th{background:#f3f3f3}
td:first-child,th:first-child{text-align:left}
.warn{background:#fff4e0;border-left:4px solid #f0a000;padding:4px 10px;margin:4px 0}
img{max-width:100%;border:1px solid #eee}code{background:#f6f6f6;padding:0 3px}
"""


def figure_to_png(fig: Figure, dpi: int = 110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def img_tag(png: bytes, alt: str) -> str:
    b64 = base64.b64encode(png).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">'


def fmt_number(v: float) -> str:
    """6 significant digits, but never fewer than ms for clock-sized values: an offset of
    an epoch-second camera clock (-1.7e9 s) must still read to the millisecond."""
    if abs(v) >= 1e5 and v == v and abs(v) != float("inf"):
        return f"{v:.3f}"
    return f"{v:.6g}"


def fmt_value(v) -> str:
    if isinstance(v, float):
        return fmt_number(v)
    if v is None:
        return "–"
    return html.escape(str(v))


def table(rows: Iterable[tuple[str, object]], header: tuple[str, str] = ("metric", "value")) -> str:
    out = [f"<table><tr><th>{html.escape(header[0])}</th><th>{html.escape(header[1])}</th></tr>"]
    for k, v in rows:
        out.append(f"<tr><td>{html.escape(str(k))}</td><td>{fmt_value(v)}</td></tr>")
    out.append("</table>")
    return "".join(out)


def page(title: str, body: str) -> str:
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title><style>{STYLE}</style></head>"
        f"<body><h1>{html.escape(title)}</h1>{body}</body></html>"
    )


def warnings_block(warnings: Iterable[str]) -> str:
    items = [f"<div class='warn'>{html.escape(w)}</div>" for w in warnings]
    return "".join(items) if items else "<p>No warnings.</p>"


def mapping_table(m: Mapping[str, object], keys: Iterable[str]) -> str:
    return table((k, m.get(k)) for k in keys if k in m)
