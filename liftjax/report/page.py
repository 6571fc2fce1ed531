"""report.html as one self-contained file: its figures embedded as data URIs, so the page can be
mailed or moved without the PNGs beside it (report.md links the files instead)."""

from __future__ import annotations

import base64
import html
from pathlib import Path


def figure(folder: Path, name: str) -> str:
    """An <img> of folder/name (a PNG the report wrote) with the image inside the tag."""
    data = base64.b64encode((Path(folder) / name).read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(name)}" style="max-width:100%">'


def write(path: Path, body: list[str]) -> None:
    """The page of `body`'s HTML fragments at `path`."""
    Path(path).write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>liftjax report</title></head><body>"
        + "\n".join(body)
        + "</body></html>\n"
    )
