"""Frame history in external memory: the last ``nt - 1`` frames of DoG words behind an
AXI4 master port."""

from __future__ import annotations

from amaranth.hdl import EnableInserter, Module, Mux, Signal
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out
from amaranth.utils import exact_log2

from tauflow.model.config import Config

from .axi4 import BURST_INCR, OKAY, Axi4Signature
from .layouts import dog_layout, history_layout, shape_of

__all__ = ["DdrHistory"]

#: Bits of a stored word: one DoG code per 16-bit little-endian memory word.
WORD_BITS = 16


def _pow2(n) -> bool:
    return isinstance(n, int) and n >= 1 and not n & (n - 1)


class DdrHistory(wiring.Component):
    """The ``cfg.nt``-frame window of each pixel, with the ``nt - 1`` older frames kept in
    external memory (DDR) through an AXI4 master port: the stream form of
    :class:`~.frame_history.FrameHistory`, with the same ``window`` / ``full`` semantics.

    Memory layout: each DoG code is one 16-bit little-endian word (sign-extended), frames
    are stored whole, bank-major: bank ``k`` (``0 <= k < nt - 1``) is the
    ``2 * width * height`` bytes at ``base + k * 2 * width * height``, pixel ``p`` (raster
    index) at byte ``2 * p`` of its bank.  Frame ``n`` since reset is written to bank
    ``n mod (nt - 1)``, so the bank it overwrites holds the oldest stored frame.  The
    stage owns ``(nt - 1) * 2 * width * height`` bytes from ``base``
    (:meth:`memory_bytes`).

    Operation: pixels are handled in chunks of ``burst_pixels`` (one burst of
    ``burst_pixels * 16 / data_width`` beats per bank).  For each chunk the stage issues
    ``nt - 1`` INCR read bursts (``arid`` 0), oldest frame's bank first, into a chunk
    buffer slot (one small memory per window position, so the buffer is in age order);
    rdata is registered and written with ``rready`` always high.  Once all of a chunk's
    read data has arrived, its input beats are taken (one per cycle), each leaves with its
    window two cycles later, and the new words go to a write buffer.  When the chunk's
    input is complete, one INCR write burst (``awid`` 0, all strobes) stores the new words
    into the oldest bank, which is the bank just read: AXI does not order reads against
    writes, so the write is issued only after all the chunk's read data has arrived.
    Reads of a chunk are issued only when no more than ``min(slots, chunks per frame) -
    1`` earlier chunks are waiting for their write response, which both frees the buffer
    slot and guarantees that the write of the same address a frame earlier has completed
    (``bresp`` received) before it is read back.  Reads run ahead of the input, up to
    ``slots`` chunks (also after reset and when the input pauses), so the read latency of
    one chunk is hidden behind the output of the previous one.

    Cycles per pixel (steady state, no stalls, a memory that returns one read beat per
    cycle): about ``max(1, (nt - 1) * 16 / data_width)``, the read data channel being the
    bottleneck (``(nt - 1) * burst_pixels * 16 / data_width`` beats per chunk of
    ``burst_pixels`` pixels; writes use the separate write channel), when ``slots`` hide
    the chunk turnaround (read of a chunk, its output, its write response); with fewer
    slots, once a chunk's output (``burst_pixels`` cycles) no longer hides the
    next-but-one chunk's reads behind the write response, more.  With one chunk per
    frame (``width * height == burst_pixels``) every chunk waits for the previous
    chunk's write response.  ``tests/test_rtl_ddr_history.py`` measures these on
    cocotbext-axi's ``AxiRam``.

    Bandwidth (:meth:`bytes_per_pixel`): ``2 * (nt - 1)`` bytes read and 2 written per
    pixel, all in full bursts.  Before the history is full the reads are made anyway (the
    memory content there is undefined), but their words are not used (see ``o``).

    On-chip memory: read buffer ``(nt - 1) * slots * burst_pixels`` words and write
    buffer ``slots * burst_pixels`` words of ``cfg.fx.dog`` (:meth:`buffer_bits`), LUT
    RAM sized; read ports
    synchronous, latency 1 cycle.

    Parameters
    ----------
    cfg : Config
    width, height : int
        Frame size; ``width * height`` must be a multiple of ``burst_pixels``.
    base : int
        Byte address of bank 0, a multiple of the burst size ``2 * burst_pixels``.
    data_width : int
        AXI data width: a power of two, 16 to ``16 * burst_pixels``.
    burst_pixels : int
        Pixels per burst (chunk): a power of two, at most 2048 (4 KB bursts), at most
        256 beats.  Bursts never cross a 4 KB boundary (they are aligned to their size).
    slots : int
        Chunks buffered on chip (2: double buffering).
    addr_width : int
        AXI address width.

    Attributes
    ----------
    i : In(stream.Signature(dog_layout(cfg)))
        DoG codes (``cfg.fx.dog``, signed), one per pixel in raster order, with
        ``sof`` / ``eol`` (passed along; the frame position comes from a pixel counter).
        Taken at most one per cycle, only once the reads of the pixel's chunk are
        complete.
    o : Out(stream.Signature(history_layout(cfg)))
        Per input beat, in order: ``win``, the pixel's ``nt`` words oldest first,
        ``win[nt - 1]`` the input word itself; ``full``: ``nt - 1`` complete frames were
        taken before this pixel's frame since reset, so all ``nt`` words are of input
        frames; and the input beat's ``sof`` / ``eol``.  Before ``full``, the words of
        frames before reset are 0 (never the undefined memory content), the others are
        already exact.  Latency 2 cycles from the input transfer (output not stalled).
    m_axi : Out(Axi4Signature(addr_width=addr_width, data_width=data_width, id_width=1))
        The memory port (AXI4 master).  IDs 0, ``awcache`` / ``arcache`` ``0b0011``
        (normal non-cacheable bufferable), ``awprot`` / ``arprot`` 0, ``*lock`` 0,
        ``*qos`` 0; ``bready`` and ``rready`` always high.
    error : Out(1)
        High for one cycle per error (the cycle after it arrived): a read beat came back
        with ``rresp`` other than OKAY or with ``rlast`` not on the burst's last beat,
        or a write response with ``bresp`` other than OKAY (errors in the same cycle
        share one).  Not sticky: whoever reports it keeps it (the core's
        ``STATUS.bus_error``, write 1 to clear; the pipeline's frame validity, which
        marks the results it may reach INVALID).  The stream goes on regardless (with
        whatever data came back: a read's words go into its chunk's windows only; a
        write's words are read back, as the memory kept them, by the next ``nt - 1``
        frames).
    read_error, write_error : Out(1)
        The two causes of ``error``, one cycle each (``error`` is their OR): an erroneous
        read beat; a write response other than OKAY (the core's ``BUS_ERRORS`` counts
        both).
    busy : Out(1)
        AXI transactions are outstanding or due: reads issued (or being issued) whose
        data has not all arrived, or chunks taken whose write response has not come
        back.  When the input pauses, low once the last taken chunk's write response and
        the read-ahead chunks' data are in (the memory then holds every frame taken);
        registered (1 cycle behind).
    """

    def __init__(self, *, cfg: Config, width: int, height: int, base: int = 0,
                 data_width: int = 64, burst_pixels: int = 16, slots: int = 2,
                 addr_width: int = 32):
        if cfg.nt < 2:
            raise ValueError("the frame history needs nt >= 2")
        if cfg.fx.dog.width > WORD_BITS:
            raise ValueError(f"DoG codes of {cfg.fx.dog.width} bits do not fit the "
                             f"{WORD_BITS}-bit memory word")
        if not _pow2(burst_pixels) or burst_pixels > 2048:
            raise ValueError(f"burst_pixels must be a power of two up to 2048 (4 KB "
                             f"bursts), not {burst_pixels!r}")
        pixels = width * height
        if pixels < 1 or pixels % burst_pixels:
            raise ValueError(f"the frame of {width} x {height} = {pixels} pixels is not a "
                             f"whole number of {burst_pixels}-pixel bursts "
                             f"(burst_pixels must divide width * height)")
        if not _pow2(data_width) or not WORD_BITS <= data_width <= WORD_BITS * burst_pixels:
            raise ValueError(f"data_width must be a power of two from {WORD_BITS} to "
                             f"{WORD_BITS} * burst_pixels = {WORD_BITS * burst_pixels}, "
                             f"not {data_width!r}")
        beats = burst_pixels * WORD_BITS // data_width
        if beats > 256:
            raise ValueError(f"{beats} beats per burst exceed AXI4's 256: use fewer "
                             f"burst_pixels or a wider data_width")
        burst_bytes = 2 * burst_pixels
        if not isinstance(base, int) or base < 0 or base % burst_bytes:
            raise ValueError(f"base {base!r} must be a non-negative multiple of the "
                             f"{burst_bytes}-byte burst")
        if not isinstance(slots, int) or slots < 1:
            raise ValueError(f"slots must be a positive integer, not {slots!r}")
        top = base + (cfg.nt - 1) * 2 * pixels
        if top > 1 << addr_width:
            raise ValueError(f"the history ends at byte {top:#x}, beyond the "
                             f"{addr_width}-bit address space")
        self._cfg, self._width, self._height = cfg, width, height
        self._base, self._dw, self._burst = base, data_width, burst_pixels
        self._slots, self._beats = slots, beats
        self._lanes = data_width // WORD_BITS
        self._word = shape_of(cfg.fx.dog)
        super().__init__({
            "i": In(stream.Signature(dog_layout(cfg))),
            "o": Out(stream.Signature(history_layout(cfg))),
            "m_axi": Out(Axi4Signature(addr_width=addr_width, data_width=data_width,
                                       id_width=1)),
            "error": Out(1),
            "read_error": Out(1),
            "write_error": Out(1),
            "busy": Out(1),
        })

    @staticmethod
    def memory_bytes(*, cfg: Config, width: int, height: int) -> int:
        """Bytes of external memory the history occupies from ``base``."""
        return (cfg.nt - 1) * 2 * width * height

    @staticmethod
    def bytes_per_pixel(cfg: Config) -> tuple[int, int]:
        """``(read, written)`` bytes of memory traffic per pixel."""
        return 2 * (cfg.nt - 1), 2

    def buffer_bits(self) -> int:
        """Bits of the on-chip chunk buffers."""
        return self._cfg.nt * self._slots * self._burst * self._cfg.fx.dog.width

    def elaborate(self, platform):
        m = Module()
        cfg = self._cfg
        nt = cfg.nt
        banks = nt - 1
        S, B, BW, W = self._slots, self._burst, self._beats, self._lanes
        lw = exact_log2(W)
        pixels = self._width * self._height
        cpf = pixels // B
        limit = min(S, cpf)
        base, bank_bytes, chunk_bytes = self._base, 2 * pixels, 2 * B
        ww = self._word.width
        axi = self.m_axi
        aw = len(axi.awaddr)

        def wrap(v, n):
            return Mux(v == n - 1, 0, v + 1)

        def counter(n, name):
            # At least 1 bit: a counter of one value stays 0 (no zero-width wires in the
            # Verilog).
            return Signal(range(max(n, 2)), name=name)

        size = exact_log2(self._dw // 8)
        m.d.comb += [
            axi.awid.eq(0), axi.awlen.eq(BW - 1), axi.awsize.eq(size),
            axi.awburst.eq(BURST_INCR), axi.awlock.eq(0), axi.awcache.eq(0b0011),
            axi.awprot.eq(0), axi.awqos.eq(0), axi.wstrb.eq((1 << self._dw // 8) - 1),
            axi.bready.eq(1),
            axi.arid.eq(0), axi.arlen.eq(BW - 1), axi.arsize.eq(size),
            axi.arburst.eq(BURST_INCR), axi.arlock.eq(0), axi.arcache.eq(0b0011),
            axi.arprot.eq(0), axi.arqos.eq(0), axi.rready.eq(1),
        ]

        # Chunk pipeline bookkeeping: chunks whose reads started and whose write response
        # is not back (bounded by the slots and by the chunks per frame), chunks whose
        # read data is complete and not yet taken, chunks taken and not yet written.
        inflight = Signal(range(limit + 1))
        ready_rd = Signal(range(S + 1))
        pend_wr = Signal(range(S + 1))
        a_start, r_done, c_done, d_start, b_ok = (Signal(name=n) for n in (
            "a_start", "r_done", "c_done", "d_start", "b_ok"))
        m.d.sync += [inflight.eq(inflight + a_start - b_ok),
                     ready_rd.eq(ready_rd + r_done - c_done),
                     pend_wr.eq(pend_wr + c_done - d_start),
                     self.busy.eq(inflight != ready_rd)]

        # --- read address channel ------------------------------------------------------
        a_act = Signal()
        a_j = counter(banks, "a_j")             # window position of the next burst
        a_b = counter(banks, "a_b")             # its bank
        a_addr = Signal(aw)
        a_chunk = counter(cpf, "a_chunk")       # chunk position in the frame
        a_off = Signal(aw)                      # its byte offset in a bank
        a_cur = counter(banks, "a_cur")         # bank of the chunk's frame (the oldest)
        a_cur_base = Signal(aw, init=base)      # its byte address
        m.d.comb += a_start.eq(~a_act & (inflight < limit))
        with m.If(a_start):
            m.d.sync += [a_act.eq(1), a_j.eq(0), a_b.eq(a_cur),
                         a_addr.eq(a_cur_base + a_off)]
        with m.If(~axi.arvalid | axi.arready):
            m.d.sync += axi.arvalid.eq(a_act)
            with m.If(a_act):
                m.d.sync += [axi.araddr.eq(a_addr), a_j.eq(a_j + 1),
                             a_b.eq(wrap(a_b, banks)),
                             a_addr.eq(Mux(a_b == banks - 1, base + a_off,
                                           a_addr + bank_bytes))]
                with m.If(a_j == banks - 1):
                    last = a_chunk == cpf - 1
                    m.d.sync += [a_act.eq(0), a_chunk.eq(wrap(a_chunk, cpf)),
                                 a_off.eq(Mux(last, 0, a_off + chunk_bytes))]
                    with m.If(last):
                        m.d.sync += [a_cur.eq(wrap(a_cur, banks)),
                                     a_cur_base.eq(Mux(a_cur == banks - 1, base,
                                                       a_cur_base + bank_bytes))]

        # --- read data channel: registered, then into the chunk buffer ------------------
        r_v = Signal()
        r_data = Signal(self._dw)
        r_resp = Signal(2)
        r_last = Signal()
        m.d.sync += [r_v.eq(axi.rvalid), r_data.eq(axi.rdata), r_resp.eq(axi.rresp),
                     r_last.eq(axi.rlast)]
        r_beat = counter(BW, "r_beat")
        r_j = counter(banks, "r_j")
        r_slot = counter(S, "r_slot")
        r_end = r_beat == BW - 1
        m.d.sync += [self.read_error.eq(0), self.write_error.eq(0)]
        m.d.comb += self.error.eq(self.read_error | self.write_error)
        with m.If(r_v):
            m.d.sync += r_beat.eq(wrap(r_beat, BW))
            with m.If(r_end):
                m.d.sync += r_j.eq(wrap(r_j, banks))
                with m.If(r_j == banks - 1):
                    m.d.sync += r_slot.eq(wrap(r_slot, S))
            with m.If((r_resp != OKAY) | (r_last != r_end)):
                m.d.sync += self.read_error.eq(1)
        m.d.comb += r_done.eq(r_v & r_end & (r_j == banks - 1))

        # --- input, window output -------------------------------------------------------
        en = Signal()
        take = Signal()
        m.d.comb += [en.eq(~self.o.valid | self.o.ready),
                     self.i.ready.eq(en & (ready_rd != 0)),
                     take.eq(self.i.valid & self.i.ready)]
        c_pix = counter(B, "c_pix")
        c_slot = counter(S, "c_slot")
        c_chunk = counter(cpf, "c_chunk")
        # Bit j: window word j is of an input frame (frames before reset read as 0).
        c_mask = Signal(banks)
        c_end = c_pix == B - 1
        m.d.comb += c_done.eq(take & c_end)
        with m.If(take):
            m.d.sync += c_pix.eq(wrap(c_pix, B))
            with m.If(c_end):
                m.d.sync += [c_slot.eq(wrap(c_slot, S)), c_chunk.eq(wrap(c_chunk, cpf))]
                with m.If(c_chunk == cpf - 1):
                    m.d.sync += c_mask.eq((c_mask >> 1) | (1 << (banks - 1)))
        c_addr = c_slot * BW + (c_pix >> lw)
        c_lane = c_pix[:lw]

        lane_shape = data.ArrayLayout(self._word, W)
        rbuf = []
        for j in range(banks):
            mem = Memory(shape=lane_shape, depth=S * BW, init=[])
            m.submodules[f"rbuf{j}"] = mem
            wp, rp = mem.write_port(), mem.read_port()
            m.d.comb += [wp.addr.eq(r_slot * BW + r_beat), wp.en.eq(r_v & (r_j == j)),
                         rp.addr.eq(c_addr), rp.en.eq(take)]
            m.d.comb += [wp.data[k].eq(r_data[WORD_BITS * k:WORD_BITS * k + ww])
                         for k in range(W)]
            rbuf.append(rp.data)

        dp = Module()
        v1, sof1, eol1 = Signal(), Signal(), Signal()
        new1 = Signal(self._word)
        sel1 = Signal(range(W)) if W > 1 else None
        mask1 = Signal(banks)
        dp.d.sync += v1.eq(take)
        with dp.If(take):
            dp.d.sync += [new1.eq(self.i.payload.dog), sof1.eq(self.i.payload.sof),
                          eol1.eq(self.i.payload.eol), mask1.eq(c_mask)]
            if W > 1:
                dp.d.sync += sel1.eq(c_lane)
        win = self.o.payload.win
        for j in range(banks):
            word = rbuf[j][sel1] if W > 1 else rbuf[j][0]
            dp.d.sync += win[j].eq(Mux(mask1[j], word, 0))
        dp.d.sync += [win[nt - 1].eq(new1), self.o.payload.full.eq(mask1[0]),
                      self.o.payload.sof.eq(sof1), self.o.payload.eol.eq(eol1),
                      self.o.valid.eq(v1)]
        m.submodules.out = EnableInserter(en)(dp)

        # --- write address and data channels --------------------------------------------
        d_act = Signal()
        d_slot = counter(S, "d_slot")
        d_chunk = counter(cpf, "d_chunk")
        d_off = Signal(aw)
        d_cur = counter(banks, "d_cur")
        d_cur_base = Signal(aw, init=base)
        w_cnt = Signal(range(BW + 1))
        m.d.comb += d_start.eq(~d_act & (pend_wr != 0))
        with m.If(d_start):
            last = d_chunk == cpf - 1
            m.d.sync += [d_act.eq(1), w_cnt.eq(0), axi.awvalid.eq(1),
                         axi.awaddr.eq(d_cur_base + d_off),
                         d_chunk.eq(wrap(d_chunk, cpf)),
                         d_off.eq(Mux(last, 0, d_off + chunk_bytes))]
            with m.If(last):
                m.d.sync += [d_cur.eq(wrap(d_cur, banks)),
                             d_cur_base.eq(Mux(d_cur == banks - 1, base,
                                               d_cur_base + bank_bytes))]
        with m.Elif(axi.awready):
            m.d.sync += axi.awvalid.eq(0)

        w_adv = ~axi.wvalid | axi.wready
        w_more = d_act & (w_cnt != BW)
        with m.If(w_adv):
            m.d.sync += [axi.wvalid.eq(w_more), axi.wlast.eq(w_cnt == BW - 1)]
            with m.If(w_more):
                m.d.sync += w_cnt.eq(w_cnt + 1)
        with m.If(d_act & ~w_more & w_adv & (~axi.awvalid | axi.awready)):
            m.d.sync += [d_act.eq(0), d_slot.eq(wrap(d_slot, S))]

        for k in range(W):
            mem = Memory(shape=self._word, depth=S * BW, init=[])
            m.submodules[f"wbuf{k}"] = mem
            wp, rp = mem.write_port(), mem.read_port()
            m.d.comb += [wp.addr.eq(c_addr), wp.data.eq(self.i.payload.dog),
                         wp.en.eq(take & (c_lane == k) if W > 1 else take),
                         rp.addr.eq(d_slot * BW + w_cnt), rp.en.eq(w_adv & w_more),
                         axi.wdata[WORD_BITS * k:WORD_BITS * (k + 1)].eq(rp.data)]

        # --- write response channel -----------------------------------------------------
        m.d.comb += b_ok.eq(axi.bvalid)
        with m.If(axi.bvalid & (axi.bresp != OKAY)):
            m.d.sync += self.write_error.eq(1)

        return m
