"""An in-process simulated bench: the plant behind the device ports, on a clock that advances only when the
host waits (benchtool.simboard.bench). For tests of procedures with no wire, and for dry runs."""

from benchtool.simboard.bench import SimBench
from benchtool.simboard.board import SimBoard
from benchtool.simboard.guard import SimGuard
from benchtool.simboard.scale import SimScale

__all__ = ["SimBench", "SimBoard", "SimGuard", "SimScale"]
