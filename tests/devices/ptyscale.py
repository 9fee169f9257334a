"""Test helper: serve a ScaleEmulator on a pty pair in-process (the host opens `.path` with pyserial).

`clock` gives the emulator its time (board time in the sweep tests, monotonic here).
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Callable

from benchtool.plant.scale_emulator import ScaleEmulator


class PtyScale:
    def __init__(self, emulator: ScaleEmulator, clock: Callable[[], float] = time.monotonic) -> None:
        self.emulator = emulator
        self.clock = clock
        self.master, slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self._slave = slave
        self._stop = False
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop:
            r, _, _ = select.select([self.master], [], [], 0.002)
            t = self.clock()
            if r:
                try:
                    self.emulator.handle_input(os.read(self.master, 1024), t)
                except OSError:
                    return
            out = self.emulator.poll(t)
            if out:
                try:
                    os.write(self.master, out)
                except OSError:
                    return

    def close(self) -> None:
        self._stop = True
        self._th.join(1)
        os.close(self.master)
        os.close(self._slave)
