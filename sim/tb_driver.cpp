// The C driver (driver/c/) inside the Verilator-only testbench (sim/tb_core.cpp, built
// with -DTB_DRIVER=1 by runner.build_core_exe(driver=...)): this shim is the driver's
// register-access function pair over the core's s_axil port.  Each access runs AXI4-Lite
// handshakes on the Verilated model, one clock cycle at a time through the testbench's
// cycle function (video idle, the DDR memory model served), and fails the run on a
// response other than OKAY or an access that does not complete.
#include "tb_driver.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "tauflow_drv.h"
#include "tauflow_io.h"

namespace {

struct Shim {
    Vtop *top;
    const tauflow::Cycle *cycle;
    long cycles;
};

constexpr long kAccessLimit = 1000;   // cycles one access may take
constexpr int kIdleCycles = 64;       // cycles of one tauflow_idle

void fail(const char *what, uint32_t offset) {
    std::fprintf(stderr, "tb_core: driver %s of 0x%02x failed\n", what, offset);
    std::exit(1);
}

void step(Shim *s, const std::function<void()> &sample) {
    (*s->cycle)(sample);
    ++s->cycles;
}

}  // namespace

#define AXIL(x) t->s_axil___05F##x

extern "C" uint32_t tauflow_reg_read(tauflow_dev_t *dev, uint32_t offset) {
    Shim *s = static_cast<Shim *>(dev->ctx);
    Vtop *t = s->top;
    bool ar = false, r = false;
    uint32_t data = 0, resp = 0;
    AXIL(araddr) = offset;
    AXIL(arvalid) = 1;
    for (long k = 0; !r; ++k) {
        if (k > kAccessLimit) fail("read", offset);
        step(s, [&] {
            if (!ar && AXIL(arready)) {
                ar = true;
            } else if (ar && AXIL(rvalid) && AXIL(rready)) {
                r = true;
                data = AXIL(rdata);
                resp = AXIL(rresp);
            }
        });
        if (ar) AXIL(arvalid) = 0;
    }
    if (resp) fail("read (SLVERR)", offset);
    return data;
}

extern "C" void tauflow_reg_write(tauflow_dev_t *dev, uint32_t offset, uint32_t value) {
    Shim *s = static_cast<Shim *>(dev->ctx);
    Vtop *t = s->top;
    bool aw = false, w = false, b = false;
    uint32_t resp = 0;
    AXIL(awaddr) = offset;
    AXIL(wdata) = value;
    AXIL(wstrb) = 0xF;
    AXIL(awvalid) = 1;
    AXIL(wvalid) = 1;
    for (long k = 0; !b; ++k) {
        if (k > kAccessLimit) fail("write", offset);
        bool aw_now = false, w_now = false;
        step(s, [&] {
            aw_now = AXIL(awvalid) && AXIL(awready);
            w_now = AXIL(wvalid) && AXIL(wready);
            if (aw && w && AXIL(bvalid) && AXIL(bready)) {
                b = true;
                resp = AXIL(bresp);
            }
        });
        if (aw_now) { aw = true; AXIL(awvalid) = 0; }
        if (w_now) { w = true; AXIL(wvalid) = 0; }
    }
    if (resp) fail("write (SLVERR)", offset);
}

extern "C" void tauflow_idle(tauflow_dev_t *dev) {
    Shim *s = static_cast<Shim *>(dev->ctx);
    for (int k = 0; k < kIdleCycles; ++k) step(s, [] {});
}

namespace tauflow {

int driver_setup(Vtop *top, const Cycle &cycle, const char *forest, const char *threshold) {
    Shim shim{top, &cycle, 0};
    tauflow_dev_t dev = {nullptr, 0, -1, &shim};
    tauflow_info_t info;
    int err = tauflow_probe(&dev, &info);
    if (err) {
        std::fprintf(stderr, "tb_core: driver probe: %s\n", tauflow_strerror(err));
        return 1;
    }
    if (threshold) tauflow_set_threshold(&dev, std::strtoull(threshold, nullptr, 16));
    if (forest) {
        // One line per tree: "n w0 w1 ... w(n-1)", the words in hex.
        FILE *f = std::fopen(forest, "r");
        if (!f) {
            std::fprintf(stderr, "tb_core: cannot read the forest %s\n", forest);
            return 2;
        }
        std::vector<std::vector<uint64_t>> trees;
        unsigned long n;
        while (std::fscanf(f, "%lu", &n) == 1) {
            std::vector<uint64_t> t(n);
            for (auto &w : t) {
                unsigned long long v;
                if (std::fscanf(f, "%llx", &v) != 1) {
                    std::fclose(f);
                    std::fprintf(stderr, "tb_core: %s: a tree is cut short\n", forest);
                    return 2;
                }
                w = v;
            }
            trees.push_back(t);
        }
        std::fclose(f);
        size_t stride = 0;
        for (auto &t : trees) stride = t.size() > stride ? t.size() : stride;
        std::vector<uint64_t> words(trees.size() * stride);
        std::vector<size_t> nodes;
        for (size_t k = 0; k < trees.size(); ++k) {
            std::copy(trees[k].begin(), trees[k].end(), words.begin() + k * stride);
            nodes.push_back(trees[k].size());
        }
        if (trees.size() != info.n_trees) {
            std::fprintf(stderr, "tb_core: the forest has %zu trees, the core %u\n",
                         trees.size(), info.n_trees);
            return 2;
        }
        err = tauflow_load_forest(&dev, words.data(), stride, nodes.data(),
                                  static_cast<unsigned>(trees.size()), 1);
        if (err) {
            std::fprintf(stderr, "tb_core: driver load_forest: %s\n", tauflow_strerror(err));
            return 1;
        }
    }
    return 0;
}

}  // namespace tauflow
