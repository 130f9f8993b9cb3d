// The C driver's shim in the Verilator-only testbench (tb_driver.cpp).
#ifndef TAUFLOW_TB_DRIVER_H
#define TAUFLOW_TB_DRIVER_H

#include <functional>

#include "Vtop.h"

namespace tauflow {

// One clock cycle of the testbench with the video idle: the callback runs after the
// inputs of the cycle are settled, before the rising edge (where handshakes are seen).
using Cycle = std::function<void(const std::function<void()> &)>;

// Through the C driver: probe the core, set the threshold (hex code, or nullptr), load
// the forest of the file (one line per tree, "n w0 ... w(n-1)", hex words; or nullptr)
// into the inactive bank and commit it.  0 on success; prints why and returns 1
// (driver error) or 2 (bad input) otherwise.
int driver_setup(Vtop *top, const Cycle &cycle, const char *forest, const char *threshold);

}  // namespace tauflow

#endif  // TAUFLOW_TB_DRIVER_H
