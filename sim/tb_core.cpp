// Verilator-only testbench of the whole core (no cocotb: about 20x faster, for long
// regressions at 320x240 and for the throughput figures of `make report`).
//
// tb_core <pixels.u8> <width> <height> <frames> <results.bin> <n_out> [stall_seed [pattern]]
//
// Streams <frames> camera frames of <width> x <height> uint8 pixels (raster order) into
// s_axis (tuser on each frame's first pixel, tlast at each line's end) and collects
// <n_out> result beats from m_axis into <results.bin>: per beat the 64-bit tdata
// (little endian) and one byte tuser | tlast << 1.  AXI4-Lite is held idle.  With a
// stall seed, s_axis and m_axis follow the stall pattern (sim/stalls.h, the vocabulary
// of tauflow.sim.stalls; default "random:p=0.25": a quarter of the cycles stall), seeded
// with stall_seed (s_axis: a new pixel is offered only on a go cycle, tvalid then held
// until taken) and stall_seed + 1 (m_axis tready); without one, the video is offered
// every cycle and results taken every cycle.
// After the last beat it runs 1000 more cycles and fails if anything else comes out.
// Prints one line of "key=value" figures: cycles, the cycle of every input and output
// frame start, in_wait_max (the longest run of cycles a pixel was offered and refused)
// and lat_max (the longest time, in cycles, from a pixel's input transfer to its result
// beat's; -1 when the core downsamples and the beats do not pair up).
//
// Built with -DTB_DDR=1 (runner.build_core_exe does so when the core has the m_axi port,
// frame_store="ddr"), an AXI4 memory model answers m_axi (AxiMem below; with a stall
// seed, its channels follow the same pattern).  It fails the run on an AXI protocol
// error of the core or when transactions are still outstanding at the end, and adds the
// figures mem_rd / mem_wr (read / write bursts completed) and mem_lo / mem_hi (the byte
// range [mem_lo, mem_hi) the bursts covered).
//
// Built with -DTB_DRIVER=1 (runner.build_core_exe(driver=...)), the C driver (driver/c/,
// through the register-access shim tb_driver.cpp) probes the core after reset and, with
// the options --threshold=HEX (an energy threshold code) and --forest=FILE (node words,
// one line per tree: "n w0 ... w(n-1)" in hex), sets the threshold and loads the forest
// into the inactive bank and commits it, before the video starts.  Options may stand
// anywhere among the arguments.  --mem-latency=N (DDR builds) delays every read burst and
// write response of the memory model by N cycles (below).  --fault=SPEC (DDR builds,
// repeatable) answers chosen memory beats with an error (Faults below) and adds the figure
// fault_hits.  --flags=FILE gives the input's framing beat by beat: one byte per pixel of
// <pixels.u8>, tuser | tlast << 1 (malformed frames included); the pixel count is then the
// file's size, <frames> is ignored and lat_max is -1.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "Vtop.h"
#include "stalls.h"
#include "verilated.h"
#ifdef TB_DRIVER
#include "tb_driver.h"
#endif

#ifdef TB_DDR
// ---- AXI4 slave memory behind m_axi (DDR frame-store builds, -DTB_DDR=1) -------------
//
// A byte array that grows on demand (up to TB_DDR_MAX_BYTES; bytes never written read as
// a fixed pseudo-random pattern of their address, not as zeros, so a design that used
// undefined memory content would show it).  INCR bursts of any size up to the bus width
// (narrow and unaligned start addresses included), any ID, answered OKAY in order.  The
// W beats are accepted into a FIFO independent of AW (data may come before its address)
// and written to the array once their burst's address is in; the write response is
// given after the burst's last beat is written, and a read beat takes its data from the
// array when it is first presented.  Protocol errors of the master (a burst type other
// than INCR, a size wider than the bus, a burst crossing 4 KB, wlast not on the last
// beat, valid dropped or payload changed before ready) fail the run.  With a stall seed:
// awready, wready and arready drop and bvalid and rvalid are held back (never withdrawn
// once shown) on the stall cycles of the pattern (seeds stall_seed + 2 .. + 6, one per
// channel), and unless the pattern is "none" each read burst waits 0..16 extra cycles,
// each write response 0..8 (SplitMix64 seeded with stall_seed + 7).  With
// --mem-latency=N every read burst's first beat and every write response also waits N
// cycles more (a controller's latency, bursts still pipelined: each waits from its own
// address or last beat).
#include <deque>

#ifndef TB_DDR_MAX_BYTES
#define TB_DDR_MAX_BYTES (1ull << 28)
#endif
#define AXI(x) top_->m_axi___05F##x

template <typename T>
static uint8_t port_byte(const T &p, int k) {
    return static_cast<uint8_t>(static_cast<uint64_t>(p) >> (8 * k));
}
template <std::size_t N>
static uint8_t port_byte(const VlWide<N> &p, int k) {
    return static_cast<uint8_t>(p.at(static_cast<size_t>(k / 4)) >> (8 * (k % 4)));
}
template <typename T>
static bool port_bit(const T &p, int k) {
    return (static_cast<uint64_t>(p) >> k) & 1;
}
template <std::size_t N>
static bool port_bit(const VlWide<N> &p, int k) {
    return (p.at(static_cast<size_t>(k / 32)) >> (k % 32)) & 1;
}
template <typename T>
static void port_set(T &p, const uint8_t *b, int n) {
    uint64_t v = 0;
    for (int j = n - 1; j >= 0; --j) v = v << 8 | b[j];
    p = static_cast<T>(v);
}
template <std::size_t N>
static void port_set(VlWide<N> &p, const uint8_t *b, int n) {
    for (size_t w = 0; w < N; ++w) {
        uint32_t v = 0;
        for (int j = 3; j >= 0; --j) {
            int k = static_cast<int>(4 * w) + j;
            v = v << 8 | (k < n ? b[k] : 0);
        }
        p.at(w) = v;
    }
}

// ---- Error responses (--fault=SPEC): the rules of tauflow.sim.faults ----------------
//
// The same rule language and selection as the Python benches' FaultyMemory (that
// module's docstring): a spec "op:name=value,..." (op read or write; resp slverr or
// decerr; first, count, lo, hi, p, seed, limit), beats of each direction numbered from 0
// in the order the memory serves them (a read beat when first presented, a write beat
// when stored), the first rule whose selectors all hold decides, each rule with its own
// SplitMix64 drawn once per beat the index and address selectors let through.  A read
// beat hit is answered with zero data and the rule's rresp; a write beat hit is dropped
// (the old bytes stay) and its burst's bresp is the largest code of its beats hit.  The
// specs come from Fault.spec, which has validated them; a spec this parser cannot read
// stops the run.
class Faults {
  public:
    bool add(const std::string &spec) {
        Rule r;
        const size_t colon = spec.find(':');
        const std::string op = spec.substr(0, colon);
        if (op != "read" && op != "write") return false;
        r.write = op == "write";
        std::string rest = colon == std::string::npos ? "" : spec.substr(colon + 1);
        while (!rest.empty()) {
            const size_t comma = rest.find(',');
            const std::string item = rest.substr(0, comma);
            rest = comma == std::string::npos ? "" : rest.substr(comma + 1);
            const size_t eq = item.find('=');
            if (eq == std::string::npos) return false;
            const std::string k = item.substr(0, eq), v = item.substr(eq + 1);
            char *end = nullptr;
            if (k == "resp") {
                if (v == "slverr") r.code = 2;
                else if (v == "decerr") r.code = 3;
                else return false;
                continue;
            }
            if (k == "p") {
                r.p = std::strtod(v.c_str(), &end);
            } else {
                const uint64_t x = std::strtoull(v.c_str(), &end, 0);
                if (k == "first") r.first = x;
                else if (k == "count") r.count = x;
                else if (k == "lo") r.lo = x;
                else if (k == "hi") r.hi = x;
                else if (k == "seed") r.rng = tauflow::SplitMix64(x);
                else if (k == "limit") r.limit = x;
                else return false;
            }
            if (end == v.c_str() || *end) return false;
        }
        rules_.push_back(r);
        return true;
    }

    bool any() const { return !rules_.empty(); }

    // The response code (0 OKAY) of the next beat of its direction: len bytes at addr.
    int select(bool write, uint64_t addr, int len, long cycle) {
        const uint64_t k = beat_[write]++;
        for (Rule &r : rules_) {
            if (r.write != write) continue;
            if (k < r.first || (r.count && k >= r.first + r.count)) continue;
            if (addr + static_cast<uint64_t>(len) <= r.lo || (r.hi && addr >= r.hi)) continue;
            if (r.p < 1 && r.rng.u32() >= static_cast<uint32_t>(r.p * 4294967296.0)) continue;
            if (r.limit && r.hits >= r.limit) continue;
            ++r.hits;
            hits_.push_back({write, k, r.code, cycle});
            return r.code;
        }
        return 0;
    }

    // "op:beat:resp:cycle" of every beat hit, comma-separated.
    std::string text() const {
        std::string out;
        for (const Hit &h : hits_)
            out += (out.empty() ? "" : ",") + std::string(h.write ? "write" : "read") + ":" +
                   std::to_string(h.beat) + ":" + std::to_string(h.code) + ":" +
                   std::to_string(h.cycle);
        return out;
    }

  private:
    struct Rule {
        bool write = false;
        int code = 2;
        uint64_t first = 0, count = 0, lo = 0, hi = 0, limit = 0, hits = 0;
        double p = 1.0;
        tauflow::SplitMix64 rng{0};
    };
    struct Hit {
        bool write;
        uint64_t beat;
        int code;
        long cycle;
    };
    std::vector<Rule> rules_;
    uint64_t beat_[2] = {0, 0};
    std::vector<Hit> hits_;
};

class AxiMem {
  public:
    static constexpr int BUS = static_cast<int>(sizeof(Vtop::m_axi___05Fwdata));  // bytes

    AxiMem(Vtop *top, const std::string &pattern, uint64_t seed, long latency, Faults *faults)
        : top_(top), stall_(tauflow::Stall(pattern, seed).stalls()), latency_(latency),
          faults_(faults),
          rng_(seed + 5),
          go_{{pattern, seed}, {pattern, seed + 1}, {pattern, seed + 2}, {pattern, seed + 3},
              {pattern, seed + 4}} {}

    // Outputs held during reset.
    void idle() {
        AXI(awready) = 0; AXI(wready) = 0; AXI(arready) = 0;
        AXI(bvalid) = 0; AXI(rvalid) = 0; AXI(bresp) = 0; AXI(rresp) = 0; AXI(rlast) = 0;
    }

    // Drive the slave outputs for this cycle (after the falling edge; they do not look
    // at the master's valids).
    void drive(long cycle) {
        bool go[5];
        for (int k = 0; k < 5; ++k) go[k] = go_[k].next();   // aw, w, b, ar, r
        AXI(awready) = aw_.size() < 16 && go[0];
        AXI(wready) = w_.size() < 1024 && go[1];
        AXI(arready) = ar_.size() < 16 && go[3];
        if (!b_shown_ && !b_.empty() && b_.front().due <= cycle && go[2]) {
            AXI(bid) = b_.front().id;
            AXI(bresp) = b_.front().resp;
            b_shown_ = true;
        }
        AXI(bvalid) = b_shown_;
        if (!r_shown_ && !ar_.empty() && ar_.front().due <= cycle && go[4]) {
            const Burst &a = ar_.front();
            uint8_t beat[BUS > 0 ? BUS : 1] = {};
            int lo, hi;
            uint64_t addr = beat_addr(a, r_beat_, lo, hi);
            grow(addr - lo + hi);
            const int code = faults_->select(false, addr, hi - lo, cycle);
            if (!code)
                for (int k = lo; k < hi; ++k) beat[k] = mem_[addr - lo + k];
            port_set(AXI(rdata), beat, BUS);
            AXI(rid) = a.id;
            AXI(rresp) = code;
            AXI(rlast) = r_beat_ == a.len;
            r_shown_ = true;
        }
        AXI(rvalid) = r_shown_;
    }

    // After the combinational settle with this cycle's inputs: take the transfers.
    void update(long cycle) {
        cycle_ = cycle;
        check_stable(cycle);
        if (AXI(awvalid) && AXI(awready)) {
            aw_.push_back(
                burst(AXI(awaddr), AXI(awlen), AXI(awsize), AXI(awburst), AXI(awid), "AW"));
            note(aw_.back());
        }
        if (AXI(wvalid) && AXI(wready)) {
            WBeat wb;
            for (int k = 0; k < BUS; ++k) {
                wb.data[k] = port_byte(AXI(wdata), k);
                wb.strb[k] = port_bit(AXI(wstrb), k);
            }
            wb.last = AXI(wlast);
            w_.push_back(wb);
        }
        if (AXI(bvalid) && AXI(bready)) {
            b_.pop_front();
            b_shown_ = false;
            ++writes_;
        }
        if (AXI(arvalid) && AXI(arready)) {
            Burst b = burst(AXI(araddr), AXI(arlen), AXI(arsize), AXI(arburst), AXI(arid), "AR");
            b.due = cycle + 1 + latency_ + (stall_ ? rng_.below(17) : 0);
            ar_.push_back(b);
            note(b);
        }
        if (AXI(rvalid) && AXI(rready)) {
            r_shown_ = false;
            if (r_beat_ == ar_.front().len) {
                ar_.pop_front();
                r_beat_ = 0;
                ++reads_;
            } else {
                ++r_beat_;
            }
        }
        // Write the beats whose burst address is in.
        while (!aw_.empty() && !w_.empty()) {
            const Burst &a = aw_.front();
            const WBeat &wb = w_.front();
            int lo, hi;
            uint64_t addr = beat_addr(a, w_beat_, lo, hi);
            grow(addr - lo + hi);
            const int code = faults_->select(true, addr, hi - lo, cycle);
            if (code > w_code_) w_code_ = code;
            for (int k = lo; k < hi && !code; ++k)
                if (wb.strb[k]) mem_[addr - lo + k] = wb.data[k];
            bool end = w_beat_ == a.len;
            if (wb.last != end)
                fail(cycle, end ? "wlast missing on the last beat of a write burst"
                                : "wlast before the last beat of a write burst");
            w_.pop_front();
            if (end) {
                b_.push_back({0, 0, 0, 0, a.id,
                              cycle + 1 + latency_ + (stall_ ? rng_.below(9) : 0), w_code_});
                aw_.pop_front();
                w_beat_ = 0;
                w_code_ = 0;
            } else {
                ++w_beat_;
            }
        }
    }

    bool idle_now() const {
        return aw_.empty() && w_.empty() && b_.empty() && ar_.empty() && !b_shown_ && !r_shown_;
    }
    const std::string &error() const { return error_; }
    long reads() const { return reads_; }
    long writes() const { return writes_; }
    uint64_t lo() const { return touched_ ? lo_ : 0; }
    uint64_t hi() const { return hi_; }

  private:
    struct Burst {
        uint64_t addr;
        int len, size, type;
        uint32_t id;
        long due;
        int resp;     // B: the burst's response code
    };
    struct WBeat {
        uint8_t data[BUS];
        bool strb[BUS];
        bool last;
    };

    Burst burst(uint64_t addr, int len, int size, int type, uint32_t id, const char *ch) {
        Burst b{addr, len, size, type, id, 0, 0};
        char msg[160];
        if (type != 1) {
            std::snprintf(msg, sizeof msg, "%s burst type %d at 0x%llx (only INCR is modelled)",
                          ch, type, static_cast<unsigned long long>(addr));
            fail(-1, msg);
        } else if ((1 << size) > BUS) {
            std::snprintf(msg, sizeof msg, "%s size %d (%d bytes) wider than the %d-byte bus", ch,
                          size, 1 << size, BUS);
            fail(-1, msg);
        } else {
            uint64_t n = 1ull << size;
            uint64_t last = (addr & ~(n - 1)) + static_cast<uint64_t>(len) * n;
            if ((addr >> 12) != (last >> 12)) {
                std::snprintf(msg, sizeof msg, "%s burst at 0x%llx of %d beats crosses 4 KB", ch,
                              static_cast<unsigned long long>(addr), len + 1);
                fail(-1, msg);
            }
        }
        return b;
    }

    // Byte address of the first byte lane of beat k (the bus-aligned address) and the
    // lanes [lo, hi) the beat carries.
    static uint64_t beat_addr(const Burst &b, int k, int &lo, int &hi) {
        uint64_t n = 1ull << b.size;
        uint64_t a = k == 0 ? b.addr : (b.addr & ~(n - 1)) + static_cast<uint64_t>(k) * n;
        uint64_t bus_base = a & ~static_cast<uint64_t>(BUS - 1);
        lo = static_cast<int>(a - bus_base);
        hi = static_cast<int>(((a & ~(n - 1)) - bus_base) + n);
        return bus_base + lo;
    }

    void grow(uint64_t end) {
        if (end > TB_DDR_MAX_BYTES) {
            fail(-1, "access beyond the memory model's TB_DDR_MAX_BYTES");
            return;
        }
        if (end > mem_.size()) {
            size_t old = mem_.size();
            mem_.resize(end);
            for (size_t a = old; a < end; ++a)
                mem_[a] = static_cast<uint8_t>((a * 0x9E3779B1ull) >> 13);
        }
    }

    void check_stable(long cycle) {
        // A valid, once up, stays up with its payload until ready (AXI4 A3.2.1).
        Held now{AXI(awvalid) != 0, AXI(awaddr), AXI(awlen),
                 AXI(arvalid) != 0, AXI(araddr), AXI(arlen)};
        if (held_.aw && !now.aw) fail(cycle, "awvalid dropped before awready");
        else if (held_.aw && (now.awaddr != held_.awaddr || now.awlen != held_.awlen))
            fail(cycle, "AW payload changed before awready");
        if (held_.ar && !now.ar) fail(cycle, "arvalid dropped before arready");
        else if (held_.ar && (now.araddr != held_.araddr || now.arlen != held_.arlen))
            fail(cycle, "AR payload changed before arready");
        WBeat wnow;
        for (int k = 0; k < BUS; ++k) {
            wnow.data[k] = port_byte(AXI(wdata), k);
            wnow.strb[k] = port_bit(AXI(wstrb), k);
        }
        wnow.last = AXI(wlast);
        if (w_held_ && !AXI(wvalid)) fail(cycle, "wvalid dropped before wready");
        else if (w_held_ && !same(wnow, w_prev_)) fail(cycle, "W payload changed before wready");
        now.aw = now.aw && !AXI(awready);
        now.ar = now.ar && !AXI(arready);
        held_ = now;
        w_held_ = AXI(wvalid) && !AXI(wready);
        w_prev_ = wnow;
    }

    static bool same(const WBeat &a, const WBeat &b) {
        for (int k = 0; k < BUS; ++k)
            if (a.data[k] != b.data[k] || a.strb[k] != b.strb[k]) return false;
        return a.last == b.last;
    }

    // The byte range [lo, hi) the accepted bursts cover.
    void note(const Burst &b) {
        uint64_t n = 1ull << b.size;
        uint64_t end = (b.addr & ~(n - 1)) + static_cast<uint64_t>(b.len + 1) * n;
        if (!touched_ || b.addr < lo_) lo_ = b.addr;
        if (end > hi_) hi_ = end;
        touched_ = true;
    }

    void fail(long cycle, const char *msg) {
        if (!error_.empty()) return;
        error_ = std::string("m_axi: ") + msg + " (cycle " +
                 std::to_string(cycle >= 0 ? cycle : cycle_) + ")";
    }

    struct Held {
        bool aw;
        uint64_t awaddr;
        int awlen;
        bool ar;
        uint64_t araddr;
        int arlen;
    };

    Vtop *top_;
    bool stall_;
    long latency_;                // --mem-latency
    Faults *faults_;              // --fault
    tauflow::SplitMix64 rng_;     // read and write response latencies
    tauflow::Stall go_[5];        // aw, w, b, ar, r
    std::vector<uint8_t> mem_;
    std::deque<Burst> aw_, ar_, b_;
    std::deque<WBeat> w_;
    int w_beat_ = 0, r_beat_ = 0, w_code_ = 0;
    bool b_shown_ = false, r_shown_ = false, w_held_ = false, touched_ = false;
    WBeat w_prev_{};
    Held held_{false, 0, 0, false, 0, 0};
    uint64_t lo_ = 0, hi_ = 0;
    long reads_ = 0, writes_ = 0, cycle_ = 0;
    std::string error_;
};
#endif

int main(int argc, char **argv) {
    const char *opt_forest = nullptr, *opt_threshold = nullptr, *opt_flags = nullptr;
    long opt_mem_latency = 0;
    std::vector<std::string> opt_faults;
    {
        int k = 1;
        for (int j = 1; j < argc; ++j) {
            const std::string a = argv[j];
            if (a.rfind("--forest=", 0) == 0) opt_forest = argv[j] + 9;
            else if (a.rfind("--threshold=", 0) == 0) opt_threshold = argv[j] + 12;
            else if (a.rfind("--flags=", 0) == 0) opt_flags = argv[j] + 8;
            else if (a.rfind("--fault=", 0) == 0) opt_faults.push_back(argv[j] + 8);
            else if (a.rfind("--mem-latency=", 0) == 0) {
                char *end = nullptr;
                opt_mem_latency = std::strtol(argv[j] + 14, &end, 10);
                if (end == argv[j] + 14 || *end || opt_mem_latency < 0) {
                    std::fprintf(stderr, "tb_core: --mem-latency wants cycles >= 0, got %s\n",
                                 argv[j] + 14);
                    return 2;
                }
            }
            else argv[k++] = argv[j];
        }
        argc = k;
    }
#ifndef TB_DDR
    if (opt_mem_latency || !opt_faults.empty()) {
        std::fprintf(stderr, "tb_core: --mem-latency / --fault need a build with the AXI4 "
                             "memory model (-DTB_DDR=1)\n");
        return 2;
    }
#else
    Faults faults;
    for (const std::string &spec : opt_faults)
        if (!faults.add(spec)) {
            std::fprintf(stderr, "tb_core: cannot read the fault spec %s\n", spec.c_str());
            return 2;
        }
#endif
#ifndef TB_DRIVER
    if (opt_forest || opt_threshold) {
        std::fprintf(stderr, "tb_core: --forest / --threshold need a build with the C driver "
                             "(-DTB_DRIVER=1)\n");
        return 2;
    }
#endif
    if (argc < 7) {
        std::fprintf(stderr, "usage: tb_core pixels.u8 width height frames results.bin n_out "
                             "[seed [pattern]]\n");
        return 2;
    }
    const std::string in_path = argv[1], out_path = argv[5];
    const long w = std::atol(argv[2]), h = std::atol(argv[3]), n = std::atol(argv[4]);
    const long n_out = std::atol(argv[6]);
    const uint64_t seed = argc > 7 ? std::strtoull(argv[7], nullptr, 10) : 0;
    const std::string pattern = argc > 8 ? argv[8] : argc > 7 ? "random:p=0.25" : "none";
    std::unique_ptr<tauflow::Stall> go_in, go_out;
    try {
        go_in.reset(new tauflow::Stall(pattern, seed));
        go_out.reset(new tauflow::Stall(pattern, seed + 1));
    } catch (const std::invalid_argument &e) {
        std::fprintf(stderr, "tb_core: %s\n", e.what());
        return 2;
    }

    // The input's framing: generated (tuser on each frame's first pixel, tlast at each
    // line's end), or beat by beat from --flags.
    std::vector<uint8_t> in_flags;
    if (opt_flags) {
        FILE *g = std::fopen(opt_flags, "rb");
        if (!g) {
            std::fprintf(stderr, "tb_core: cannot read %s\n", opt_flags);
            return 2;
        }
        for (int c; (c = std::fgetc(g)) != EOF;) in_flags.push_back(static_cast<uint8_t>(c));
        std::fclose(g);
    }
    std::vector<uint8_t> px(opt_flags ? in_flags.size() : static_cast<size_t>(w * h * n));
    FILE *f = std::fopen(in_path.c_str(), "rb");
    if (!f || std::fread(px.data(), 1, px.size(), f) != px.size()) {
        std::fprintf(stderr, "tb_core: cannot read %zu pixels from %s\n", px.size(), in_path.c_str());
        return 2;
    }
    std::fclose(f);

    auto ctx = std::make_unique<VerilatedContext>();
    ctx->commandArgs(argc, argv);
    auto top = std::make_unique<Vtop>(ctx.get());

    top->s_axil___05Fawvalid = 0;
    top->s_axil___05Fwvalid = 0;
    top->s_axil___05Farvalid = 0;
    top->s_axil___05Fbready = 1;
    top->s_axil___05Frready = 1;
    top->s_axis___05Ftvalid = 0;
    top->m_axis___05Ftready = 0;
#ifdef TB_DDR
    AxiMem axi(top.get(), pattern, seed + 2, opt_mem_latency, &faults);
    axi.idle();
#endif
    top->rst = 1;
    for (int k = 0; k < 4; ++k) {
        top->clk = 0; top->eval();
        top->clk = 1; top->eval();
    }
    top->rst = 0;
    // The core's reset is registered (runner.registered_reset): one more cycle to leave it.
    top->clk = 0; top->eval();
    top->clk = 1; top->eval();
#ifdef TB_DRIVER
    {
        const tauflow::Cycle idle_cycle = [&](const std::function<void()> &sample) {
            top->clk = 0;
#ifdef TB_DDR
            axi.drive(0);
#endif
            top->eval();
#ifdef TB_DDR
            axi.update(0);
#endif
            sample();
            top->clk = 1;
            top->eval();
        };
        int err = tauflow::driver_setup(top.get(), idle_cycle, opt_forest, opt_threshold);
        if (err) return err;
    }
#endif

    std::vector<uint64_t> data;
    std::vector<uint8_t> flags;
    std::vector<long> in_sof, out_sof;
    data.reserve(static_cast<size_t>(n_out));
    flags.reserve(static_cast<size_t>(n_out));
    long cycle = 0, next = 0, extra = 0, after = -1;
    const long total = static_cast<long>(px.size());
    // Waits: the longest run of cycles s_axis was offered and refused, and (one result
    // beat per input pixel, no downsampling) the longest time from a pixel's input
    // transfer to its result beat's output transfer.
    const bool per_beat = n_out == total && !opt_flags;
    std::vector<long> in_cycle;
    if (per_beat) in_cycle.reserve(static_cast<size_t>(total));
    long refused = 0, in_wait_max = 0, lat_max = -1;
    const long limit = 2000 + 400 * total;
    bool offer = false;
    while (true) {
        // The falling edge needs no eval of its own: nothing is clocked on it, and every
        // output is already settled by the rising edge's eval; the one eval below settles
        // the falling clock and this cycle's inputs together (each eval() recomputes the
        // input-dependent logic once, half of the model's time on the large builds).
        top->clk = 0;
        // A new pixel is offered on a go cycle of the pattern, then held until taken.
        const bool go = go_in->next();
        if (!offer && next < total && go) offer = true;
        top->s_axis___05Ftvalid = offer;
        bool first = false;
        if (offer) {
            long x = next % w, y = (next / w) % h;
            first = opt_flags ? (in_flags[static_cast<size_t>(next)] & 1) : (x == 0 && y == 0);
            top->s_axis___05Ftdata = px[static_cast<size_t>(next)];
            top->s_axis___05Ftuser = first;
            top->s_axis___05Ftlast = opt_flags ? (in_flags[static_cast<size_t>(next)] >> 1) & 1
                                               : (x == w - 1);
        }
        top->m_axis___05Ftready = go_out->next();
#ifdef TB_DDR
        axi.drive(cycle);
#endif
        top->eval();
#ifdef TB_DDR
        axi.update(cycle);
        if (!axi.error().empty()) {
            std::fprintf(stderr, "tb_core: %s\n", axi.error().c_str());
            return 1;
        }
#endif
        bool in_x = top->s_axis___05Ftvalid && top->s_axis___05Ftready;
        bool out_x = top->m_axis___05Ftvalid && top->m_axis___05Ftready;
        if (in_x && first) in_sof.push_back(cycle);
        refused = (top->s_axis___05Ftvalid && !top->s_axis___05Ftready) ? refused + 1 : 0;
        if (refused > in_wait_max) in_wait_max = refused;
        if (in_x && per_beat) in_cycle.push_back(cycle);
        if (out_x) {
            if (static_cast<long>(data.size()) < n_out) {
                if (per_beat && data.size() < in_cycle.size()) {
                    const long lat = cycle - in_cycle[data.size()];
                    if (lat > lat_max) lat_max = lat;
                }
                data.push_back(static_cast<uint64_t>(top->m_axis___05Ftdata));
                uint8_t fl = (top->m_axis___05Ftuser & 1) | ((top->m_axis___05Ftlast & 1) << 1);
                flags.push_back(fl);
                if (fl & 1) out_sof.push_back(cycle);
            } else {
                ++extra;
            }
        }
        top->clk = 1;
        top->eval();
        if (in_x) {
            ++next;
            offer = false;
        }
        ++cycle;
        if (after < 0 && static_cast<long>(data.size()) == n_out) after = cycle;
        if (after >= 0 && cycle - after > 1000) break;
        if (cycle > limit) {
            std::fprintf(stderr, "tb_core: timeout after %ld cycles: %zu of %ld results, %ld of %ld pixels taken\n",
                         cycle, data.size(), n_out, next, total);
            return 1;
        }
    }
    top->final();
#ifdef TB_DDR
    if (!axi.idle_now()) {
        std::fprintf(stderr, "tb_core: m_axi transactions still outstanding 1000 cycles "
                             "after the last result\n");
        return 1;
    }
#endif
    FILE *o = std::fopen(out_path.c_str(), "wb");
    if (!o) { std::fprintf(stderr, "tb_core: cannot write %s\n", out_path.c_str()); return 2; }
    for (size_t k = 0; k < data.size(); ++k) {
        uint8_t b[9];
        for (int j = 0; j < 8; ++j) b[j] = static_cast<uint8_t>(data[k] >> (8 * j));
        b[8] = flags[k];
        std::fwrite(b, 1, 9, o);
    }
    std::fclose(o);
    std::printf("cycles=%ld extra=%ld in_wait_max=%ld lat_max=%ld in_sof=", after, extra,
                in_wait_max, lat_max);
    for (size_t k = 0; k < in_sof.size(); ++k) std::printf("%s%ld", k ? "," : "", in_sof[k]);
    std::printf(" out_sof=");
    for (size_t k = 0; k < out_sof.size(); ++k) std::printf("%s%ld", k ? "," : "", out_sof[k]);
#ifdef TB_DDR
    std::printf(" mem_rd=%ld mem_wr=%ld mem_lo=%llu mem_hi=%llu", axi.reads(), axi.writes(),
                static_cast<unsigned long long>(axi.lo()),
                static_cast<unsigned long long>(axi.hi()));
    if (faults.any()) std::printf(" fault_hits=%s", faults.text().c_str());
#endif
    std::printf("\n");
    return extra ? 1 : 0;
}
