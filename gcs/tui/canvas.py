"""A braille-dot canvas for drawing the plan view in a terminal (2 x 4 dots per character cell).

Pure: draw points, lines and circles in dot coordinates, put text labels in cells, then
:meth:`BrailleCanvas.render` gives a :class:`rich.text.Text`.  A cell takes the style of the last
thing drawn in it, so draw the background (paths) first and the vehicles last.
"""

from __future__ import annotations

import math

from rich.text import Text

_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))  # [row][col] within a cell


class BrailleCanvas:
    def __init__(self, cols: int, rows: int):
        self.cols, self.rows = max(cols, 1), max(rows, 1)
        self.width, self.height = self.cols * 2, self.rows * 4
        self._bits = [[0] * self.cols for _ in range(self.rows)]
        self._style: list[list[str]] = [[""] * self.cols for _ in range(self.rows)]
        self._text: dict[tuple[int, int], tuple[str, str]] = {}

    def dot(self, x: float, y: float, style: str = "") -> None:
        """Set the dot at (x, y): x to the right, y downwards, in dots."""
        xi, yi = int(math.floor(x)), int(math.floor(y))
        if 0 <= xi < self.width and 0 <= yi < self.height:
            r, c = yi // 4, xi // 2
            self._bits[r][c] |= _BITS[yi % 4][xi % 2]
            if style:
                self._style[r][c] = style

    def line(self, x0: float, y0: float, x1: float, y1: float, style: str = "") -> None:
        n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
        if n > 4 * (self.width + self.height):  # far outside: skip rather than walk it
            return
        for i in range(n + 1):
            f = i / n
            self.dot(x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, style)

    def polyline(self, pts, style: str = "") -> None:
        for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
            self.line(x0, y0, x1, y1, style)

    def circle(self, cx: float, cy: float, r: float, style: str = "", fill: bool = False) -> None:
        if r < 0.75:
            self.dot(cx, cy, style)
            return
        if fill:
            for yy in range(int(cy - r), int(cy + r) + 1):
                h = math.sqrt(max(r * r - (yy - cy) ** 2, 0.0))
                self.line(cx - h, yy, cx + h, yy, style)
            return
        n = max(12, int(2 * math.pi * r))
        for i in range(n):
            a = 2 * math.pi * i / n
            self.dot(cx + r * math.cos(a), cy + r * math.sin(a), style)

    def text(self, x: float, y: float, label: str, style: str = "") -> None:
        """Write ``label`` starting at the cell holding dot (x, y)."""
        r, c = int(y) // 4, int(x) // 2
        for i, ch in enumerate(label):
            if 0 <= r < self.rows and 0 <= c + i < self.cols:
                self._text[(r, c + i)] = (ch, style)

    def copy(self) -> "BrailleCanvas":
        """A copy to draw on (e.g. the live layer over a cached background)."""
        c = BrailleCanvas(self.cols, self.rows)
        c._bits = [row[:] for row in self._bits]
        c._style = [row[:] for row in self._style]
        c._text = dict(self._text)
        return c

    def render(self) -> Text:
        """The canvas as text; runs of blank cells become one span (cheap to draw)."""
        out = Text(no_wrap=True, overflow="crop")
        for r in range(self.rows):
            run, run_style = [], None
            bits, styles = self._bits[r], self._style[r]
            for c in range(self.cols):
                cell = self._text.get((r, c))
                if cell is not None:
                    ch, st = cell
                else:
                    b = bits[c]
                    ch, st = (chr(0x2800 + b), styles[c]) if b else (" ", "")
                st = st or ""
                # blanks merge into runs; dots and labels stay one cell a span, so exported SVGs
                # (whose fonts lack braille and fall back to other widths) keep every cell in place
                if run and (st != run_style or ch != " " or run[-1] != " "):
                    out.append("".join(run), run_style or None)
                    run = []
                run_style = st
                run.append(ch)
            if run:
                out.append("".join(run), run_style or None)
            if r < self.rows - 1:
                out.append("\n")
        return out
