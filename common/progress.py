"""Progress of the long loops (training, stage 2, evaluation, builds).

On a terminal a tqdm bar shows it; otherwise (stderr redirected to a file, a
pipeline's log) :class:`ProgressLog` writes a line through ``logging`` every
``every`` seconds: where the loop is, the rate, the loss where there is one, and
the time left, e.g.::

    train coord: 120/400 steps (30%), epoch 3/10, batch 8/40, 2.31 steps/s, loss 0.06432, ETA 2m01s

The lines go to the logger ``common.progress`` at level INFO: a program that logs
at WARNING can still show them with ``logging.getLogger("common.progress").setLevel(logging.INFO)``.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from typing import Callable

from common.errors import InputError
from common.format import duration
from common.options import option

#: The logger of the progress lines.
LOGGER = "common.progress"
#: Seconds between two progress lines by default.
DEFAULT_EVERY = 30.0
#: Range of the ``--progress-every`` options (a day at most).
EVERY_RANGE = (0, 86400)


def progress_option():
    """The ``--progress-every`` option field of a command's options dataclass."""
    return option(DEFAULT_EVERY, help="seconds between two progress lines, logged when stderr is not a "
                                      "terminal (0: at every update)", unit="s", range=EVERY_RANGE)


def on_terminal() -> bool:
    """Whether stderr is a terminal (where a tqdm bar is shown instead of log lines)."""
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


def check_every(every, culprit: str = "--progress-every") -> float:
    """``every`` as a float, or InputError naming ``culprit`` unless it is a finite number in
    :data:`EVERY_RANGE`."""
    try:
        value = float(every)
    except (TypeError, ValueError):
        raise InputError(culprit, f"must be a number of seconds, got {every!r}") from None
    if not EVERY_RANGE[0] <= value <= EVERY_RANGE[1]:
        raise InputError(culprit, f"must be in {EVERY_RANGE[0]}..{EVERY_RANGE[1]} seconds, got {every!r}")
    return value


class ProgressLog:
    """One log line every ``every`` seconds about a loop of ``total`` units.

    ``unit`` is singular (``"step"``). :meth:`update` counts units done (``where`` says
    more about the position, ``loss`` is averaged until the next line); a line is logged
    when ``every`` seconds have passed since the previous one (``every=0``: at every
    update). The rate and the ETA count the units done since this object was made
    (``done`` were done before: a resumed run). Disabled (``enabled=False``) it does nothing.
    """

    def __init__(self, what: str, total: int, unit: str, every: float = DEFAULT_EVERY, done: int = 0,
                 enabled: bool = True, clock: Callable[[], float] = time.monotonic):
        self.what, self.total, self.unit, self.every = what, int(total), unit, check_every(every)
        self.enabled = enabled
        self.clock = clock
        self.start_done = self.done = int(done)
        self.start = self.last = clock()
        self.loss_sum, self.loss_n = 0.0, 0
        self.log = logging.getLogger(LOGGER)

    def update(self, n: int = 1, where: str = "", loss: float | None = None) -> None:
        """``n`` more units done; log a line when it is time."""
        self.done += n
        if loss is not None:
            self.loss_sum += loss
            self.loss_n += 1
        if self.enabled and self.clock() - self.last >= self.every:
            self.log.info("%s", self.line(where))
            self.last = self.clock()
            self.loss_sum, self.loss_n = 0.0, 0

    def line(self, where: str = "") -> str:
        """The progress line as it stands."""
        seconds = self.clock() - self.start
        rate = (self.done - self.start_done) / seconds if seconds > 0 else float("nan")
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        pct = f" ({100 * self.done / self.total:.0f}%)" if self.total > 0 else ""
        parts = [f"{self.done}/{self.total} {self.unit}s{pct}"]
        if where:
            parts.append(where)
        parts.append(f"{rate:.3g} {self.unit}s/s" if math.isfinite(rate) else f"- {self.unit}s/s")
        if self.loss_n:
            parts.append(f"loss {self.loss_sum / self.loss_n:.5f}")
        parts.append(f"ETA {duration(left)}")
        return f"{self.what}: " + ", ".join(parts)

    def close(self) -> None:
        """Log the closing line (units done, time taken) when enabled."""
        if self.enabled:
            seconds = self.clock() - self.start
            self.log.info("%s: done, %d/%d %ss in %s", self.what, self.done, self.total, self.unit,
                          duration(seconds))


class Progress:
    """A tqdm bar when ``enabled`` and stderr is a terminal, otherwise (when ``enabled``)
    a :class:`ProgressLog`: the progress of stage 2, of the evaluation and of a build.
    ``done`` of the ``total`` units were done before (a resumed run)."""

    def __init__(self, what: str, total: int, unit: str, enabled: bool = True, every: float = DEFAULT_EVERY,
                 terminal: bool | None = None, done: int = 0):
        terminal = on_terminal() if terminal is None else terminal
        self.bar = None
        if enabled and terminal:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=what, unit=unit, initial=done)
        self.lines = ProgressLog(what, total, unit, every, done=done, enabled=enabled and not terminal)

    def update(self, n: int = 1, where: str = "") -> None:
        if self.bar is not None:
            self.bar.update(n)
        self.lines.update(n, where)

    def write(self, text: str) -> None:
        """Print ``text`` on stdout (above the bar, when there is one)."""
        if self.bar is not None:
            self.bar.write(text)
        else:
            print(text)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.lines.close()
