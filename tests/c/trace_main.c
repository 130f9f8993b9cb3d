/* The C driver over a tracing back end (tests/test_c_driver.py): the register window
 * is an array (STATUS write-1-to-clear); every access is printed ("R off" / "W off value", hex) so the test can
 * compare the C driver's traffic with the Python driver's.
 *
 * usage: trace_main INIT WORDS THRESHOLD
 *   INIT: lines "offset value" (hex) preloading the window;
 *   WORDS: one line per tree, "n w0 w1 ... w(n-1)" (hex words);
 *   THRESHOLD: the energy threshold code to set (hex).
 * Runs probe, set_threshold, clear_status (all), enable_irq (frame_done), clear_irq
 * (all), load_forest (commit), wait_frame (1
 * frame, 3 polls), printing each result as "= name value". */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>

#include "tauflow_drv.h"
#include "tauflow_io.h"

#define MAX_TREES 64
#define MAX_NODES 4096

static uint32_t window[sizeof(tauflow_t) / 4];
static uint64_t words[MAX_TREES * MAX_NODES];

uint32_t tauflow_reg_read(tauflow_dev_t *dev, uint32_t offset)
{
    (void)dev;
    printf("R %" PRIx32 "\n", offset);
    return window[offset >> 2];
}

void tauflow_reg_write(tauflow_dev_t *dev, uint32_t offset, uint32_t value)
{
    (void)dev;
    printf("W %" PRIx32 " %" PRIx32 "\n", offset, value);
    if (offset == TAUFLOW_OFF(STATUS))
        window[offset >> 2] &= ~value; /* write 1 to clear */
    else
        window[offset >> 2] = value;
}

void tauflow_idle(tauflow_dev_t *dev)
{
    (void)dev;
    printf("I\n");
}

int main(int argc, char **argv)
{
    tauflow_dev_t dev = {0, 0, -1, 0};
    tauflow_info_t info;
    size_t nodes[MAX_TREES];
    unsigned n_trees = 0;
    unsigned long off, val, n;
    unsigned long long code;
    FILE *f;
    if (argc != 4)
        return 2;
    f = fopen(argv[1], "r");
    if (!f)
        return 2;
    while (fscanf(f, "%lx %lx", &off, &val) == 2)
        if (off / 4 < sizeof window / 4)
            window[off / 4] = (uint32_t)val;
    fclose(f);
    f = fopen(argv[2], "r");
    if (!f)
        return 2;
    while (n_trees < MAX_TREES && fscanf(f, "%lu", &n) == 1) {
        unsigned long long w;
        size_t i;
        if (n > MAX_NODES)
            return 2;
        for (i = 0; i < n; i++) {
            if (fscanf(f, "%llx", &w) != 1)
                return 2;
            words[(size_t)n_trees * MAX_NODES + i] = w;
        }
        nodes[n_trees++] = n;
    }
    fclose(f);
    code = strtoull(argv[3], 0, 16);
    printf("= probe %d\n", tauflow_probe(&dev, &info));
    printf("= info %u %u %u %u %u %u %u\n", info.version_major, info.width, info.height,
           info.nt, info.n_trees, info.ddr, info.ttc_code_bits);
    tauflow_set_threshold(&dev, code);
    tauflow_clear_status(&dev, TAUFLOW_STATUS_ALL);
    tauflow_enable_irq(&dev, TAUFLOW__IRQ_ENABLE__FRAME_DONE_bm);
    tauflow_clear_irq(&dev, TAUFLOW_IRQ_ALL);
    printf("= load %d\n", tauflow_load_forest(&dev, words, MAX_NODES, nodes, n_trees, 1));
    printf("= wait %d\n", tauflow_wait_frame(&dev, 1, 3));
    return 0;
}
