// The stall vocabulary of tauflow.sim.stalls (sim/stalls.py) in C++, for sim/tb_core.cpp:
// the same generator and the same rules, so a pattern and a seed give the same cycles in
// the Python benches and here (tests/test_stalls.py compares the two).
//
//   tauflow::Stall s("random:p=0.25", seed);   // or "none", "periodic:go=3,stall=2",
//   bool go = s.next();                         // "random:p=0.3,burst=4", "long"
//
// next() gives one decision per cycle: true lets a beat go (a source may start a new
// beat, a sink holds ready high), false stalls.  Parameters left out of the spec take
// the defaults of KINDS in stalls.py.  An unknown kind or parameter throws
// std::invalid_argument.
#pragma once

#include <cstdint>
#include <cstdlib>
#include <stdexcept>
#include <string>

namespace tauflow {

// SplitMix64 (Steele, Lea and Flood 2014), as tauflow.sim.stalls.SplitMix64.
class SplitMix64 {
  public:
    explicit SplitMix64(uint64_t seed = 0) : state_(seed) {}
    uint64_t next64() {
        uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    uint32_t u32() { return static_cast<uint32_t>(next64() >> 32); }
    // Uniform in 0 .. n - 1 (1 <= n < 2**32).
    uint32_t below(uint32_t n) {
        return static_cast<uint32_t>((static_cast<uint64_t>(u32()) * n) >> 32);
    }

  private:
    uint64_t state_;
};

class Stall {
  public:
    Stall(const std::string &spec, uint64_t seed) : rng_(seed) {
        const size_t colon = spec.find(':');
        const std::string kind = spec.substr(0, colon);
        const std::string rest = colon == std::string::npos ? "" : spec.substr(colon + 1);
        if (kind == "none") {
            kind_ = NONE;
        } else if (kind == "periodic") {
            kind_ = PERIODIC;
            a_ = 3, b_ = 2;
        } else if (kind == "random") {
            kind_ = RANDOM;
            b_ = 1;
        } else if (kind == "long") {
            kind_ = RUNS;
            a_ = 200, a_max_ = 1000, b_ = 2000, b_max_ = 6000;
        } else {
            throw std::invalid_argument("unknown stall pattern '" + kind + "'");
        }
        double p = 0.3;
        size_t pos = 0;
        while (pos < rest.size()) {
            size_t end = rest.find(',', pos);
            if (end == std::string::npos) end = rest.size();
            std::string item = rest.substr(pos, end - pos);
            size_t eq = item.find('=');
            const std::string k = item.substr(0, eq);
            const std::string v = eq == std::string::npos ? "" : item.substr(eq + 1);
            long n = std::strtol(v.c_str(), nullptr, 10);
            if (kind_ == PERIODIC && k == "go") a_ = n;
            else if (kind_ == PERIODIC && k == "stall") b_ = n;
            else if (kind_ == RANDOM && k == "p") p = std::strtod(v.c_str(), nullptr);
            else if (kind_ == RANDOM && k == "burst") b_ = n;
            else if (kind_ == RUNS && k == "go_min") a_ = n;
            else if (kind_ == RUNS && k == "go_max") a_max_ = n;
            else if (kind_ == RUNS && k == "stall_min") b_ = n;
            else if (kind_ == RUNS && k == "stall_max") b_max_ = n;
            else throw std::invalid_argument("stall pattern '" + kind + "' has no parameter '" +
                                             k + "'");
            pos = end + 1;
        }
        const bool bad_runs = kind_ == PERIODIC ? a_ < 1 || b_ < 1
                              : kind_ == RANDOM ? b_ < 1 || !(p > 0 && p < 1)
                              : kind_ == RUNS ? a_ < 1 || b_ < 1 || a_ > a_max_ || b_ > b_max_
                                              : false;
        if (bad_runs) throw std::invalid_argument("stall pattern '" + spec + "': bad parameters");
        if (kind_ == RANDOM) {
            threshold_ = static_cast<uint64_t>(p * 4294967296.0);
            if (b_ > 1) {
                // Runs: go 1 .. 2 g - 1 (g = round(burst (1 - p) / p), in integers as
                // stalls.py), stall 1 .. 2 burst - 1.
                uint64_t t = threshold_, bu = static_cast<uint64_t>(b_);
                uint64_t g = (2 * bu * ((1ull << 32) - t) + t) / (2 * t);
                if (g < 1) g = 1;
                kind_ = RUNS;
                a_ = 1, a_max_ = static_cast<long>(2 * g - 1);
                b_max_ = 2 * b_ - 1, b_ = 1;
            }
        }
    }

    bool next() {
        switch (kind_) {
            case NONE:
                return true;
            case PERIODIC: {
                bool go = phase_ < a_;
                if (++phase_ == a_ + b_) phase_ = 0;
                return go;
            }
            case RANDOM:
                return rng_.u32() >= threshold_;
            case RUNS:
            default:
                while (left_ == 0) {
                    going_ = !going_;
                    left_ = going_ ? a_ + rng_.below(static_cast<uint32_t>(a_max_ - a_ + 1))
                                   : b_ + rng_.below(static_cast<uint32_t>(b_max_ - b_ + 1));
                }
                --left_;
                return going_;
        }
    }

    bool stalls() const { return kind_ != NONE; }

  private:
    enum Kind { NONE, PERIODIC, RANDOM, RUNS };
    Kind kind_ = NONE;
    SplitMix64 rng_;
    long a_ = 0, b_ = 0, a_max_ = 0, b_max_ = 0, phase_ = 0, left_ = 0;
    uint64_t threshold_ = 0;
    bool going_ = false;
};

}  // namespace tauflow
