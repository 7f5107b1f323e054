"""Progress bars for :meth:`gearuq.Job.wait`: tqdm's when tqdm is installed, else one line of text on stderr."""

from __future__ import annotations

import sys
from typing import Optional

try:
    from tqdm.auto import tqdm as _tqdm
except ImportError:  # tqdm is an optional extra
    _tqdm = None


class NoBar:
    """A bar that shows nothing (``progress=False``)."""

    def update(self, fraction: float, status: str) -> None:
        """Show ``fraction`` (0 to 1) done and the job's status."""

    def close(self) -> None:
        """End the bar."""


class TextBar(NoBar):
    """``desc [#########-----------]  45% running``, redrawn in place on stderr."""

    WIDTH = 30

    def __init__(self, desc: str) -> None:
        self.desc = desc
        self._last: Optional[str] = None

    def update(self, fraction: float, status: str) -> None:
        """Redraw the line when what it shows changed."""
        fraction = min(max(fraction, 0.0), 1.0)
        filled = int(round(fraction * self.WIDTH))
        line = f"{self.desc} [{'#' * filled}{'-' * (self.WIDTH - filled)}] {fraction * 100:3.0f}% {status}"
        if line != self._last:
            # Pad over a longer previous line (a status word can get shorter).
            pad = max(0, len(self._last or "") - len(line))
            sys.stderr.write("\r" + line + " " * pad)
            sys.stderr.flush()
            self._last = line

    def close(self) -> None:
        """Finish the line."""
        if self._last is not None:
            sys.stderr.write("\n")
            sys.stderr.flush()


class TqdmBar(NoBar):
    """A tqdm bar counting percent: `name:  45%|████▌     | 00:03, running`."""

    def __init__(self, desc: str) -> None:
        assert _tqdm is not None
        self._bar = _tqdm(
            total=100, desc=desc, unit="%", bar_format="{l_bar}{bar}| {elapsed}{postfix}", file=sys.stderr
        )

    def update(self, fraction: float, status: str) -> None:
        """Move the bar to ``fraction`` and show the status after it."""
        self._bar.n = round(min(max(fraction, 0.0), 1.0) * 100, 1)
        self._bar.set_postfix_str(status, refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        """Close the tqdm bar."""
        self._bar.close()


def progress_bar(enabled: bool, desc: str) -> NoBar:
    """The bar :meth:`gearuq.Job.wait` draws: none, tqdm's, or the text one."""
    if not enabled:
        return NoBar()
    if _tqdm is not None:
        return TqdmBar(desc)
    return TextBar(desc)
