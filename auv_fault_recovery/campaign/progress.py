# Copyright 2026 auv_fault_recovery contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The campaign's progress line: done / total, successes so far, errors, rate and ETA.

On a terminal one line is redrawn in place (at most every REFRESH_S); elsewhere (CI logs, a
file) a full line is printed every PLAIN_PERIOD_S and at the end, so a log stays readable. The
ETA extrapolates the rate of this run (rows resumed from an earlier run do not count toward it).
Written here rather than with tqdm to keep the dependency list (and rosdep keys) to Dask.
"""

import sys
import time
from typing import TextIO

REFRESH_S = 0.25
PLAIN_PERIOD_S = 30.0


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    return f'{hours}:{rest // 60:02d}:{rest % 60:02d}' if hours else \
        f'{rest // 60}:{rest % 60:02d}'


class Progress:
    """Counts finished scenarios and reports them on a stream."""

    def __init__(self, total: int, resumed: int = 0, resumed_successes: int = 0,
                 stream: TextIO | None = None, clock=time.monotonic) -> None:
        """Start counting `total` scenarios, `resumed` of them already done earlier."""
        self.total = total
        self.done = resumed
        self.successes = resumed_successes
        self.errors = 0
        self._resumed = resumed
        self._stream = stream if stream is not None else sys.stderr
        self._tty = bool(getattr(self._stream, 'isatty', lambda: False)())
        self._clock = clock
        self._started = clock()
        self._last = -float('inf')

    def update(self, success: bool, error: bool) -> None:
        """Count one finished scenario and refresh the display when due."""
        self.done += 1
        self.successes += int(success)
        self.errors += int(error)
        now = self._clock()
        if now - self._last >= (REFRESH_S if self._tty else PLAIN_PERIOD_S) or \
                self.done == self.total:
            self._last = now
            self._show(now)

    def line(self, now: float | None = None) -> str:
        """Return the progress text."""
        now = self._clock() if now is None else now
        elapsed = now - self._started
        ran = self.done - self._resumed
        left = self.total - self.done
        eta = _duration(elapsed / ran * left) if ran and left else ('0:00' if not left else '?')
        share = self.successes / self.done if self.done else 0.0
        width = 24
        filled = int(width * self.done / self.total) if self.total else width
        return (f'[{"#" * filled}{"." * (width - filled)}] {self.done}/{self.total} '
                f'success {self.successes} ({share:.0%}) errors {self.errors} '
                f'elapsed {_duration(elapsed)} eta {eta}')

    def _show(self, now: float) -> None:
        text = self.line(now)
        if self._tty:
            end = '\n' if self.done == self.total else ''
            self._stream.write(f'\r{text}\x1b[K{end}')
        else:
            self._stream.write(text + '\n')
        self._stream.flush()

    def finish(self) -> None:
        """End the display (a newline on a terminal if the bar is not complete)."""
        if self._tty and self.done != self.total:
            self._stream.write('\n')
            self._stream.flush()
