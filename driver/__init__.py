"""Python driver of the tauflow core: the register operations over any register back end.

One set of operations (:class:`Operations`), written once against the register
description (:func:`tauflow.rtl.regmap.core_map`), runs through two front ends:

- :class:`Tauflow`: synchronous, over a back end with ``read(offset) -> int`` and
  ``write(offset, value)`` (byte offsets, 32-bit words): :class:`~.mmio.MMIO`
  (``/dev/mem``), :class:`~.mmio.UIO` (``/dev/uioN``), or PYNQ's ``pynq.MMIO`` as it is;
- :class:`AsyncTauflow`: the same operations as coroutines, over a back end whose
  ``read`` / ``write`` / ``idle`` are coroutines: :class:`~.cocotb.AxiLiteSim`
  (cocotbext-axi's ``AxiLiteMaster`` in a cocotb simulation).

:func:`~.results.decode_results` turns the result stream a DMA wrote to memory into numpy
arrays (TTC code, seconds, valid; the flow and divergence of debug builds).

A back end may also have ``idle()`` (let one poll interval pass; default: none) and
``wait_irq()`` (return when the core's ``irq`` is high or a poll interval has passed;
default: ``idle()``), and raises :class:`BusError` for a response other than OKAY.

Example (PYNQ-style, the core's AXI4-Lite slave at ``0x43C0_0000``)::

    from tauflow.driver import Tauflow
    from tauflow.driver.mmio import MMIO
    core = Tauflow(MMIO(0x43C0_0000))
    print(core.probe())
    core.load_forest("my_forest.npz")      # into the inactive bank, then commit
    core.wait_commit()
    core.wait_frame()
    print(core.counters(), core.status())
"""

from __future__ import annotations

import functools
import inspect
from dataclasses import dataclass
from pathlib import Path

from tauflow.model import fixed
from tauflow.model.config import DEFAULT, Config
from tauflow.model.forest import ForestError
from tauflow.model.nodemem import QuantForest, check_words, read_image
from tauflow.rtl.regmap import ID, VERSION, RegisterMap, core_map

__all__ = ["DriverError", "BusError", "DriverTimeout", "ForestError", "Info", "Operations",
           "Tauflow", "AsyncTauflow"]


class DriverError(Exception):
    """The core is not there, or refused an operation (one-line message)."""


class BusError(DriverError):
    """A register access answered other than OKAY."""


class DriverTimeout(DriverError):
    """A wait did not end within its number of polls."""


@dataclass(frozen=True)
class Info:
    """What :meth:`Operations.probe` reads: the ID, the register interface version
    ``(major, minor)``, the core's frame ``(width, height)`` and the BUILD fields."""

    id: int
    version: tuple[int, int]
    frame: tuple[int, int]
    build: dict


@dataclass(frozen=True)
class _Read:
    offset: int


@dataclass(frozen=True)
class _Write:
    offset: int
    value: int


class _Idle:
    pass


class _WaitIrq:
    pass


_IDLE, _WAIT_IRQ = _Idle(), _WaitIrq()


def _words_of(forest, cfg: Config) -> list[list[int]]:
    """Node words per tree of a forest given as a :class:`QuantForest`, a
    :class:`~tauflow.model.forest.Forest`, a forest file (``.npz``), a node memory image
    folder (:func:`~tauflow.model.nodemem.write_image`) or a list of word lists; a file
    or folder is checked as it is read (:class:`ForestError`)."""
    from tauflow.model.forest import Forest
    if isinstance(forest, (str, Path)):
        path = Path(forest)
        forest = read_image(path, cfg) if path.is_dir() else Forest.load(path)
    if isinstance(forest, Forest):
        if forest.config != cfg:
            raise DriverError("the forest was trained for another configuration than the "
                              "driver's (Tauflow(..., cfg=forest.config))")
        forest.check()
        forest = QuantForest.from_forest(forest, cfg)
    if isinstance(forest, QuantForest):
        return forest.words()
    return [list(tree) for tree in forest]


class Operations:
    """The driver's operations as generators of register accesses (the same code for
    every back end; :class:`Tauflow` and :class:`AsyncTauflow` run them).

    Parameters
    ----------
    cfg : Config
        The configuration the core was built for: it sets the threshold's and the node
        word's widths (:func:`~tauflow.rtl.regmap.core_map`).
    """

    #: The public operations, in the order the documentation lists them.
    NAMES = ("probe", "read", "write", "threshold", "set_threshold", "set_energy_threshold",
             "status", "clear_status", "counters", "forest_status", "load_forest",
             "commit_forest", "wait_commit", "wait_frame", "enable_irq", "irq_pending",
             "clear_irq", "wait_irq")

    def __init__(self, cfg: Config = DEFAULT):
        self.cfg = cfg
        self.map: RegisterMap = core_map(cfg)

    def _rd(self, name):
        reg = self.map[name]
        return reg.decode((yield _Read(reg.offset)))

    def _wr(self, name, **fields):
        reg = self.map[name]
        yield _Write(reg.offset, reg.encode(**fields))

    def read(self, name: str):
        """The fields of register ``name`` (field name -> value)."""
        return (yield from self._rd(name))

    def write(self, name: str, **fields: int):
        """Write register ``name`` with the given fields (the others 0)."""
        yield from self._wr(name, **fields)

    def probe(self):
        """Check the ID and the major version, read the frame size and the build; an
        :class:`Info`.  Raises :class:`DriverError` if no tauflow core answers or its
        register interface has another major version, or it was built for another
        configuration than the driver's (BUILD.nt, n_trees, ttc_code_bits)."""
        ident = (yield from self._rd("ID"))["id"]
        if ident != ID:
            raise DriverError(f"no tauflow core: ID reads 0x{ident:08x}, not 0x{ID:08x}")
        v = yield from self._rd("VERSION")
        if v["major"] != VERSION[0]:
            raise DriverError(f"register interface version {v['major']}.{v['minor']}; this "
                              f"driver speaks {VERSION[0]}.x")
        size = yield from self._rd("FRAME_SIZE")
        build = yield from self._rd("BUILD")
        want = {"nt": self.cfg.nt, "n_trees": self.cfg.n_trees,
                "ttc_code_bits": self.cfg.fx.ttc_code_bits}
        bad = [f"{k} {build[k]} (driver: {v})" for k, v in want.items() if build[k] != v]
        if bad:
            raise DriverError(f"the core was built for another configuration: "
                              f"{', '.join(bad)}")
        return Info(ident, (v["major"], v["minor"]), (size["width"], size["height"]), build)

    def threshold(self):
        """The energy threshold code in force (or written, until the next frame)."""
        lo = (yield from self._rd("THRESHOLD_LO"))["code"]
        hi = (yield from self._rd("THRESHOLD_HI"))["code"]
        return lo | hi << self.map["THRESHOLD_LO"]["code"].width

    def set_threshold(self, code: int):
        """Write the energy threshold code (unsigned, the channel totals' format); the
        core takes it at the next frame.  The high word is written first: write between
        frames, or expect one frame with the new high and the old low word."""
        lo_w = self.map["THRESHOLD_LO"]["code"].width
        hi_w = self.map["THRESHOLD_HI"]["code"].width
        if not isinstance(code, int) or not 0 <= code < 1 << (lo_w + hi_w):
            raise DriverError(f"threshold code {code!r} does not fit {lo_w + hi_w} unsigned "
                              f"bits")
        yield from self._wr("THRESHOLD_HI", code=code >> lo_w)
        yield from self._wr("THRESHOLD_LO", code=code & ((1 << lo_w) - 1))

    def set_energy_threshold(self, value: float):
        """Write the threshold of ``Config.energy_threshold`` (intensities in [0, 1]),
        coded as the fixed-point model codes it; returns the code."""
        code = fixed.energy_threshold_code(self.cfg.replace(energy_threshold=float(value)))
        yield from self.set_threshold(code)
        return code

    def status(self):
        """The sticky STATUS bits (field name -> 0 or 1)."""
        return (yield from self._rd("STATUS"))

    def clear_status(self, *names: str):
        """Clear the named STATUS bits (all when none is named)."""
        reg = self.map["STATUS"]
        names = names or tuple(f.name for f in reg.fields)
        yield from self._wr("STATUS", **{n: 1 for n in names})

    def counters(self):
        """``frames_in``, ``frames_out``, ``malformed``, ``bus_errors`` since reset."""
        out = {}
        for key, reg in (("frames_in", "FRAMES_IN"), ("frames_out", "FRAMES_OUT"),
                         ("malformed", "MALFORMED"), ("bus_errors", "BUS_ERRORS")):
            out[key] = (yield from self._rd(reg))["count"]
        return out

    def forest_status(self):
        """FOREST_STATUS: ``pending``, ``bank``, ``writable``, ``overrun``."""
        return (yield from self._rd("FOREST_STATUS"))

    def load_forest(self, forest, *, commit: bool = True):
        """Write a forest into the node memories (the inactive bank, with two), then
        commit it (``commit``): the core switches to it at the next frame
        (:meth:`wait_commit`).  ``forest``: a :class:`QuantForest`, a ``Forest``, a forest
        file (``.npz``), a node memory image folder, or a list of node word lists.
        Raises :class:`~tauflow.model.forest.ForestError` (a ``ValueError``, one line)
        for a malformed forest (:func:`~tauflow.model.nodemem.check_words`: word width,
        words per tree, a child outside the tree, depth or splits over the bounds, ...)
        and :class:`DriverError` if it has another number of trees than the core; both
        before any register access.  Raises :class:`DriverError` too if the memories are
        not writable now or the core dropped a word; returns the number of words
        written."""
        words = _words_of(forest, self.cfg)
        if len(words) != self.cfg.n_trees:
            raise DriverError(f"the forest has {len(words)} trees, the core "
                              f"{self.cfg.n_trees}")
        check_words(words, self.cfg)
        if not (yield from self._rd("FOREST_STATUS"))["writable"]:
            raise DriverError("the node memories are not writable now (a commit pending, "
                              "or one bank while the video streams)")
        yield from self._wr("STATUS", forest_dropped=1)
        lo = self.map["FOREST_DATA_LO"]["bits"].width
        n = 0
        for t, tree in enumerate(words):
            for a, w in enumerate(tree):
                yield from self._wr("FOREST_ADDR", node=a, tree=t)
                yield from self._wr("FOREST_DATA_LO", bits=w & ((1 << lo) - 1))
                yield from self._wr("FOREST_DATA_HI", bits=w >> lo)
                n += 1
        if (yield from self._rd("STATUS"))["forest_dropped"]:
            raise DriverError("the core dropped node words (FOREST_STATUS.writable fell "
                              "while loading); load again")
        if commit:
            yield from self.commit_forest()
        return n

    def commit_forest(self):
        """Make the bank just written active at the next frame."""
        yield from self._wr("FOREST_CTRL", commit=1)

    def wait_commit(self, *, max_polls: int = 100_000):
        """Wait until no commit is pending (the new forest is active)."""
        for _ in range(max_polls):
            if not (yield from self._rd("FOREST_STATUS"))["pending"]:
                return
            yield _IDLE
        raise DriverTimeout(f"the forest commit still pending after {max_polls} polls "
                            f"(is the video streaming?)")

    def enable_irq(self, *causes: str):
        """Enable exactly the named interrupt causes (IRQ_ENABLE; none: all disabled)."""
        yield from self._wr("IRQ_ENABLE", **{c: 1 for c in causes})

    def irq_pending(self):
        """IRQ_PENDING: every cause seen since last cleared, enabled or not."""
        return (yield from self._rd("IRQ_PENDING"))

    def clear_irq(self, *causes: str):
        """Clear the named pending causes (all when none is named)."""
        names = causes or tuple(f.name for f in self.map["IRQ_PENDING"].fields)
        yield from self._wr("IRQ_PENDING", **{n: 1 for n in names})

    def wait_irq(self, *, max_polls: int = 100_000):
        """Wait until an enabled cause is pending (the back end's ``wait_irq`` between
        polls: the interrupt line, or a poll interval); returns the names of the enabled
        pending causes, without clearing them (:meth:`clear_irq`)."""
        for _ in range(max_polls):
            on = (yield from self._rd("IRQ_ENABLE"))
            pending = (yield from self._rd("IRQ_PENDING"))
            hit = [k for k, v in pending.items() if v and on[k]]
            if hit:
                return hit
            yield _WAIT_IRQ
        raise DriverTimeout(f"no enabled interrupt within {max_polls} polls")

    def wait_frame(self, *, frames: int = 1, max_polls: int = 100_000):
        """Wait until ``frames`` more result frames have begun at the output
        (FRAMES_OUT); returns the new count."""
        start = (yield from self._rd("FRAMES_OUT"))["count"]
        for _ in range(max_polls):
            now = (yield from self._rd("FRAMES_OUT"))["count"]
            if (now - start) % (1 << 32) >= frames:
                return now
            yield _IDLE
        raise DriverTimeout(f"no result frame within {max_polls} polls")


def _sync(name):
    op = getattr(Operations, name)

    @functools.wraps(op)
    def method(self, *args, **kwargs):
        return self._run(getattr(self.ops, name)(*args, **kwargs))
    return method


def _async(name):
    op = getattr(Operations, name)

    @functools.wraps(op)
    async def method(self, *args, **kwargs):
        return await self._run(getattr(self.ops, name)(*args, **kwargs))
    return method


class Tauflow:
    """The driver over a synchronous back end (``read(offset) -> int``,
    ``write(offset, value)``, optional ``idle()``); every method of
    :class:`Operations` (``probe``, ``set_threshold``, ``load_forest``, ...)."""

    def __init__(self, backend, cfg: Config = DEFAULT):
        self.backend, self.ops = backend, Operations(cfg)

    def _run(self, gen):
        b = self.backend
        try:
            req = next(gen)
            while True:
                if isinstance(req, _Read):
                    req = gen.send(int(b.read(req.offset)))
                elif isinstance(req, _Write):
                    b.write(req.offset, req.value)
                    req = next(gen)
                else:
                    wait = getattr(b, "wait_irq", None) if req is _WAIT_IRQ else None
                    wait = wait or getattr(b, "idle", None)
                    if wait is not None:
                        wait()
                    req = next(gen)
        except StopIteration as stop:
            return stop.value


class AsyncTauflow:
    """The driver over a back end whose ``read`` / ``write`` (and optional ``idle``) are
    coroutines; every method of :class:`Operations` as a coroutine."""

    def __init__(self, backend, cfg: Config = DEFAULT):
        self.backend, self.ops = backend, Operations(cfg)

    async def _run(self, gen):
        b = self.backend
        try:
            req = next(gen)
            while True:
                if isinstance(req, _Read):
                    req = gen.send(int(await b.read(req.offset)))
                elif isinstance(req, _Write):
                    await b.write(req.offset, req.value)
                    req = next(gen)
                else:
                    wait = getattr(b, "wait_irq", None) if req is _WAIT_IRQ else None
                    wait = wait or getattr(b, "idle", None)
                    if wait is not None:
                        await wait()
                    req = next(gen)
        except StopIteration as stop:
            return stop.value


for _name in Operations.NAMES:
    assert inspect.isgeneratorfunction(getattr(Operations, _name)), _name
    setattr(Tauflow, _name, _sync(_name))
    setattr(AsyncTauflow, _name, _async(_name))
del _name
