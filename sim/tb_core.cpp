// Verilator-only testbench of the whole core (no cocotb: about 20x faster, for long
// regressions at 320x240 and for the throughput figures of `make report`).
//
// tb_core <pixels.u8> <width> <height> <frames> <results.bin> <n_out> [stall_seed]
//
// Streams <frames> camera frames of <width> x <height> uint8 pixels (raster order) into
// s_axis (tuser on each frame's first pixel, tlast at each line's end) and collects
// <n_out> result beats from m_axis into <results.bin>: per beat the 64-bit tdata
// (little endian) and one byte tuser | tlast << 1.  AXI4-Lite is held idle.  With a
// stall seed, s_axis tvalid and m_axis tready drop with probability 1/4 each cycle
// (seeded); without one, the video is offered every cycle and results taken every cycle.
// After the last beat it runs 1000 more cycles and fails if anything else comes out.
// Prints one line of "key=value" figures: cycles, the cycle of every input and output
// frame start, the first output's latency.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "Vtop.h"
#include "verilated.h"

int main(int argc, char **argv) {
    if (argc < 7) {
        std::fprintf(stderr, "usage: tb_core pixels.u8 width height frames results.bin n_out [seed]\n");
        return 2;
    }
    const std::string in_path = argv[1], out_path = argv[5];
    const long w = std::atol(argv[2]), h = std::atol(argv[3]), n = std::atol(argv[4]);
    const long n_out = std::atol(argv[6]);
    const bool stall = argc > 7;
    std::mt19937 rng(stall ? std::atoi(argv[7]) : 0);

    std::vector<uint8_t> px(static_cast<size_t>(w * h * n));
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
    top->rst = 1;
    for (int k = 0; k < 4; ++k) {
        top->clk = 0; top->eval();
        top->clk = 1; top->eval();
    }
    top->rst = 0;

    std::vector<uint64_t> data;
    std::vector<uint8_t> flags;
    std::vector<long> in_sof, out_sof;
    data.reserve(static_cast<size_t>(n_out));
    flags.reserve(static_cast<size_t>(n_out));
    long cycle = 0, next = 0, extra = 0, after = -1;
    const long total = w * h * n;
    const long limit = 2000 + 400 * total;
    std::uniform_int_distribution<int> coin(0, 3);
    while (true) {
        top->clk = 0;
        top->eval();
        bool offer = next < total && !(stall && coin(rng) == 0);
        top->s_axis___05Ftvalid = offer;
        if (offer) {
            long x = next % w, y = (next / w) % h;
            top->s_axis___05Ftdata = px[static_cast<size_t>(next)];
            top->s_axis___05Ftuser = (x == 0 && y == 0);
            top->s_axis___05Ftlast = (x == w - 1);
        }
        top->m_axis___05Ftready = !(stall && coin(rng) == 0);
        top->eval();
        bool in_x = top->s_axis___05Ftvalid && top->s_axis___05Ftready;
        bool out_x = top->m_axis___05Ftvalid && top->m_axis___05Ftready;
        if (in_x && next % (w * h) == 0) in_sof.push_back(cycle);
        if (out_x) {
            if (static_cast<long>(data.size()) < n_out) {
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
        if (in_x) ++next;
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
    FILE *o = std::fopen(out_path.c_str(), "wb");
    if (!o) { std::fprintf(stderr, "tb_core: cannot write %s\n", out_path.c_str()); return 2; }
    for (size_t k = 0; k < data.size(); ++k) {
        uint8_t b[9];
        for (int j = 0; j < 8; ++j) b[j] = static_cast<uint8_t>(data[k] >> (8 * j));
        b[8] = flags[k];
        std::fwrite(b, 1, 9, o);
    }
    std::fclose(o);
    std::printf("cycles=%ld extra=%ld in_sof=", after, extra);
    for (size_t k = 0; k < in_sof.size(); ++k) std::printf("%s%ld", k ? "," : "", in_sof[k]);
    std::printf(" out_sof=");
    for (size_t k = 0; k < out_sof.size(); ++k) std::printf("%s%ld", k ? "," : "", out_sof[k]);
    std::printf("\n");
    return extra ? 1 : 0;
}
