"""Memory-mapped back ends of the driver: ``/dev/mem`` (:class:`MMIO`) and Linux UIO
(:class:`UIO`).

Both map the core's register window with ``mmap`` and access it as 32-bit words
through a numpy ``uint32`` view (one aligned 32-bit load or store per access, as PYNQ's
``MMIO`` does).  Offsets are byte offsets into the window, multiples of 4.
"""

from __future__ import annotations

import mmap
import os
import select
import time
from pathlib import Path

import numpy as np

from tauflow.rtl.regmap import ADDR_WIDTH

from . import DriverError

__all__ = ["MMIO", "UIO", "WINDOW"]

#: Bytes of the core's register window (the AXI4-Lite address space).
WINDOW = 1 << ADDR_WIDTH


class _Mapped:
    def __init__(self, path, offset: int, length: int, map_offset: int, *, poll: float):
        if length % 4 or length <= 0:
            raise DriverError(f"window length {length} is not a positive multiple of 4")
        page = mmap.PAGESIZE
        start = offset - offset % page
        try:
            self._fd = os.open(path, os.O_RDWR | os.O_SYNC)
        except OSError as e:
            raise DriverError(f"cannot open {path}: {e.strerror}") from None
        try:
            self._mm = mmap.mmap(self._fd, length + offset - start, mmap.MAP_SHARED,
                                 mmap.PROT_READ | mmap.PROT_WRITE,
                                 offset=start + map_offset)
        except (OSError, ValueError) as e:
            os.close(self._fd)
            raise DriverError(f"cannot map {length} bytes of {path} at {offset:#x}: "
                              f"{e}") from None
        self._words = np.frombuffer(self._mm, np.uint32, count=length // 4,
                                    offset=offset - start)
        self.length, self.poll = length, poll

    def _index(self, offset: int) -> int:
        if not isinstance(offset, int) or offset % 4 or not 0 <= offset < self.length:
            raise DriverError(f"register offset {offset!r} is not a word of the "
                              f"{self.length}-byte window")
        return offset >> 2

    def read(self, offset: int) -> int:
        return int(self._words[self._index(offset)])

    def write(self, offset: int, value: int) -> None:
        if not isinstance(value, int) or not 0 <= value < 1 << 32:
            raise DriverError(f"register value {value!r} is not 32 unsigned bits")
        self._words[self._index(offset)] = value

    def idle(self) -> None:
        time.sleep(self.poll)

    def close(self) -> None:
        if self._mm is not None:
            del self._words
            self._mm.close()
            os.close(self._fd)
            self._mm = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class MMIO(_Mapped):
    """The register window at physical address ``base`` through ``/dev/mem`` (root,
    or another file given as ``path``); ``poll``: seconds of :meth:`idle`."""

    def __init__(self, base: int, length: int = WINDOW, *, path="/dev/mem",
                 poll: float = 1e-3):
        super().__init__(path, base, length, 0, poll=poll)


class UIO(_Mapped):
    """The register window of a UIO device (``/dev/uioN``, the core's node in the device
    tree bound to ``generic-uio``): map ``index`` of the device, its size from sysfs
    (``/sys/class/uio/uioN/maps/mapK/size``) unless ``length`` is given.
    :meth:`wait_irq` waits for the device's interrupt, at most ``irq_timeout`` seconds
    unless told otherwise."""

    def __init__(self, device="/dev/uio0", *, index: int = 0, length: int | None = None,
                 poll: float = 1e-3, irq_timeout: float = 0.1):
        self.irq_timeout = irq_timeout
        device = Path(device)
        if length is None:
            size = Path("/sys/class/uio") / device.name / "maps" / f"map{index}" / "size"
            try:
                length = min(int(size.read_text(), 0), WINDOW)
            except (OSError, ValueError) as e:
                raise DriverError(f"no size of {device} map {index} ({size}): {e}") from None
        super().__init__(device, 0, length, index * mmap.PAGESIZE, poll=poll)

    def wait_irq(self, timeout: float | None = None) -> int | None:
        """Unmask the interrupt and wait for it (``timeout`` seconds, default
        ``irq_timeout``); the device's interrupt count, or ``None`` if none came (the
        driver's :meth:`~tauflow.driver.Operations.wait_irq` then polls again)."""
        os.write(self._fd, np.uint32(1).tobytes())
        ready, _, _ = select.select([self._fd], [], [],
                                    self.irq_timeout if timeout is None else timeout)
        if not ready:
            return None
        data = os.read(self._fd, 4)
        if len(data) != 4:
            raise DriverError("the UIO device gave no interrupt count")
        return int(np.frombuffer(data, np.uint32)[0])
