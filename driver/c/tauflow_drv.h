/* C driver of the tauflow core: the operations of the Python driver (tauflow.driver).
 *
 * Every register and field comes from the header generated from the register
 * description (tauflow_regs.h: `python -m tauflow.tools.regs`, or `make verilog` into
 * build/verilog/regs/); compile with -I pointing there.  All register traffic goes
 * through one function pair, tauflow_reg_read / tauflow_reg_write (tauflow_io.h), that a
 * back end defines: tauflow_io_baremetal.c (a pointer to the AXI4-Lite window),
 * tauflow_io_linux.c (UIO or /dev/mem, mmap), or a simulation shim.
 *
 * Functions return 0 or a negative TAUFLOW_E* code (tauflow_strerror).
 */
#ifndef TAUFLOW_DRV_H
#define TAUFLOW_DRV_H

#include <stddef.h>
#include <stdint.h>

#include "tauflow_regs.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Byte offset of register REG; field F of a register word; a field value placed. */
#define TAUFLOW_OFF(REG) ((uint32_t)offsetof(tauflow_t, REG))
#define TAUFLOW_GET(word, REG, F) \
    (((uint32_t)(word) & TAUFLOW__##REG##__##F##_bm) >> TAUFLOW__##REG##__##F##_bp)
#define TAUFLOW_SET(REG, F, value) \
    (((uint32_t)(value) << TAUFLOW__##REG##__##F##_bp) & TAUFLOW__##REG##__##F##_bm)

/* ID.id: ASCII "TauF"; the register interface's major version this driver speaks. */
#define TAUFLOW_ID 0x54617546u
#define TAUFLOW_VERSION_MAJOR 0u

enum {
    TAUFLOW_OK = 0,
    TAUFLOW_ENODEV = -1,   /* ID is not TAUFLOW_ID */
    TAUFLOW_EVERSION = -2, /* another major version of the register interface */
    TAUFLOW_ECONFIG = -3,  /* the forest does not fit the core */
    TAUFLOW_EBUSY = -4,    /* node memories not writable now */
    TAUFLOW_EDROPPED = -5, /* the core dropped node words */
    TAUFLOW_ETIMEOUT = -6, /* a wait ran out of polls */
    TAUFLOW_EIO = -7       /* a file or mapping could not be opened or read */
};

/* A core: the back end's handle (regs: the mapped register window). */
typedef struct tauflow_dev {
    volatile uint32_t *regs;
    size_t length;
    int fd;
    void *ctx;
} tauflow_dev_t;

typedef struct tauflow_info {
    uint32_t id;
    unsigned version_major, version_minor;
    unsigned width, height;
    unsigned nt, n_trees, downsample, ddr, debug, ttc_code_bits;
} tauflow_info_t;

typedef struct tauflow_counters {
    uint32_t frames_in, frames_out, malformed, bus_errors;
} tauflow_counters_t;

/* STATUS: every sticky bit. */
#define TAUFLOW_STATUS_ALL                                                              \
    (TAUFLOW__STATUS__SHORT_LINE_bm | TAUFLOW__STATUS__LONG_LINE_bm |                   \
     TAUFLOW__STATUS__EARLY_SOF_bm | TAUFLOW__STATUS__STRAY_bm |                        \
     TAUFLOW__STATUS__BUS_ERROR_bm | TAUFLOW__STATUS__FOREST_DROPPED_bm)

/* IRQ_ENABLE / IRQ_PENDING: every interrupt cause. */
#define TAUFLOW_IRQ_ALL                                                                 \
    (TAUFLOW__IRQ_PENDING__FRAME_DONE_bm | TAUFLOW__IRQ_PENDING__MALFORMED_bm |         \
     TAUFLOW__IRQ_PENDING__BUS_ERROR_bm | TAUFLOW__IRQ_PENDING__FOREST_COMMITTED_bm)

const char *tauflow_strerror(int err);
int tauflow_probe(tauflow_dev_t *dev, tauflow_info_t *info);
uint64_t tauflow_threshold(tauflow_dev_t *dev);
/* High word first: the core takes the code at the next frame. */
void tauflow_set_threshold(tauflow_dev_t *dev, uint64_t code);
uint32_t tauflow_status(tauflow_dev_t *dev);
void tauflow_clear_status(tauflow_dev_t *dev, uint32_t mask);
void tauflow_counters(tauflow_dev_t *dev, tauflow_counters_t *c);
uint32_t tauflow_forest_status(tauflow_dev_t *dev);
/* Write n_trees trees (tree t: words[t * stride + i], i < nodes[t]) into the inactive
 * bank, then commit if asked; TAUFLOW_EBUSY if not writable, TAUFLOW_EDROPPED if the
 * core dropped a word. */
int tauflow_load_forest(tauflow_dev_t *dev, const uint64_t *words, size_t stride,
                        const size_t *nodes, unsigned n_trees, int commit);
void tauflow_commit_forest(tauflow_dev_t *dev);
int tauflow_wait_commit(tauflow_dev_t *dev, unsigned long max_polls);
/* Enable exactly the causes of `mask` (TAUFLOW__IRQ_ENABLE__*_bm); irq is high while an
 * enabled cause is pending. */
void tauflow_enable_irq(tauflow_dev_t *dev, uint32_t mask);
uint32_t tauflow_irq_pending(tauflow_dev_t *dev);
void tauflow_clear_irq(tauflow_dev_t *dev, uint32_t mask);
/* Wait until `frames` more result frames have begun (FRAMES_OUT). */
int tauflow_wait_frame(tauflow_dev_t *dev, uint32_t frames, unsigned long max_polls);

#ifdef __cplusplus
}
#endif

#endif /* TAUFLOW_DRV_H */
