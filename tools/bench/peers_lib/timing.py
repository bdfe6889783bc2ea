"""Wall and CPU time together: on a shared machine the CPU time of a 1-thread run is the figure
that load from other processes disturbs least, so both are recorded."""

import dataclasses
import time


@dataclasses.dataclass
class Lap:
    wall_s: float = 0.0
    cpu_s: float = 0.0  # this process, all threads

    def __add__(self, other):
        return Lap(self.wall_s + other.wall_s, self.cpu_s + other.cpu_s)


class Stopwatch:
    def __init__(self):
        self._wall = time.perf_counter()
        self._cpu = time.process_time()

    def lap(self):
        return Lap(time.perf_counter() - self._wall, time.process_time() - self._cpu)
