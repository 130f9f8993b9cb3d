/* C driver of the tauflow core (tauflow_drv.h): the same register traffic, operation
 * for operation, as the Python driver's tauflow.driver.Operations. */
#include "tauflow_drv.h"
#include "tauflow_io.h"

#define RD(REG) tauflow_reg_read(dev, TAUFLOW_OFF(REG))
#define WR(REG, v) tauflow_reg_write(dev, TAUFLOW_OFF(REG), (v))

const char *tauflow_strerror(int err)
{
    switch (err) {
    case TAUFLOW_OK: return "ok";
    case TAUFLOW_ENODEV: return "no tauflow core (ID)";
    case TAUFLOW_EVERSION: return "another major version of the register interface";
    case TAUFLOW_ECONFIG: return "the forest does not fit the core";
    case TAUFLOW_EBUSY: return "the node memories are not writable now";
    case TAUFLOW_EDROPPED: return "the core dropped node words";
    case TAUFLOW_ETIMEOUT: return "timed out";
    case TAUFLOW_EIO: return "cannot open or read the device or file";
    default: return "unknown error";
    }
}

int tauflow_probe(tauflow_dev_t *dev, tauflow_info_t *info)
{
    uint32_t v, size, build;
    info->id = TAUFLOW_GET(RD(ID), ID, ID);
    if (info->id != TAUFLOW_ID)
        return TAUFLOW_ENODEV;
    v = RD(VERSION);
    info->version_major = TAUFLOW_GET(v, VERSION, MAJOR);
    info->version_minor = TAUFLOW_GET(v, VERSION, MINOR);
    if (info->version_major != TAUFLOW_VERSION_MAJOR)
        return TAUFLOW_EVERSION;
    size = RD(FRAME_SIZE);
    info->width = TAUFLOW_GET(size, FRAME_SIZE, WIDTH);
    info->height = TAUFLOW_GET(size, FRAME_SIZE, HEIGHT);
    build = RD(BUILD);
    info->nt = TAUFLOW_GET(build, BUILD, NT);
    info->n_trees = TAUFLOW_GET(build, BUILD, N_TREES);
    info->downsample = TAUFLOW_GET(build, BUILD, DOWNSAMPLE);
    info->ddr = TAUFLOW_GET(build, BUILD, DDR);
    info->debug = TAUFLOW_GET(build, BUILD, DEBUG);
    info->ttc_code_bits = TAUFLOW_GET(build, BUILD, TTC_CODE_BITS);
    return TAUFLOW_OK;
}

uint64_t tauflow_threshold(tauflow_dev_t *dev)
{
    uint64_t lo = TAUFLOW_GET(RD(THRESHOLD_LO), THRESHOLD_LO, CODE);
    uint64_t hi = TAUFLOW_GET(RD(THRESHOLD_HI), THRESHOLD_HI, CODE);
    return lo | hi << TAUFLOW__THRESHOLD_LO__CODE_bw;
}

void tauflow_set_threshold(tauflow_dev_t *dev, uint64_t code)
{
    WR(THRESHOLD_HI, TAUFLOW_SET(THRESHOLD_HI, CODE, code >> TAUFLOW__THRESHOLD_LO__CODE_bw));
    WR(THRESHOLD_LO, TAUFLOW_SET(THRESHOLD_LO, CODE, code));
}

uint32_t tauflow_status(tauflow_dev_t *dev)
{
    return RD(STATUS);
}

void tauflow_clear_status(tauflow_dev_t *dev, uint32_t mask)
{
    WR(STATUS, mask & TAUFLOW_STATUS_ALL);
}

void tauflow_counters(tauflow_dev_t *dev, tauflow_counters_t *c)
{
    c->frames_in = TAUFLOW_GET(RD(FRAMES_IN), FRAMES_IN, COUNT);
    c->frames_out = TAUFLOW_GET(RD(FRAMES_OUT), FRAMES_OUT, COUNT);
    c->malformed = TAUFLOW_GET(RD(MALFORMED), MALFORMED, COUNT);
    c->bus_errors = TAUFLOW_GET(RD(BUS_ERRORS), BUS_ERRORS, COUNT);
}

uint32_t tauflow_forest_status(tauflow_dev_t *dev)
{
    return RD(FOREST_STATUS);
}

void tauflow_commit_forest(tauflow_dev_t *dev)
{
    WR(FOREST_CTRL, TAUFLOW_SET(FOREST_CTRL, COMMIT, 1));
}

int tauflow_load_forest(tauflow_dev_t *dev, const uint64_t *words, size_t stride,
                        const size_t *nodes, unsigned n_trees, int commit)
{
    unsigned t;
    size_t i;
    const unsigned lo_bits = TAUFLOW__FOREST_DATA_LO__BITS_bw;
    for (t = 0; t < n_trees; t++)
        if (nodes[t] > stride || nodes[t] > (size_t)TAUFLOW__FOREST_ADDR__NODE_bm + 1)
            return TAUFLOW_ECONFIG;
    if (!TAUFLOW_GET(RD(FOREST_STATUS), FOREST_STATUS, WRITABLE))
        return TAUFLOW_EBUSY;
    WR(STATUS, TAUFLOW_SET(STATUS, FOREST_DROPPED, 1));
    for (t = 0; t < n_trees; t++) {
        for (i = 0; i < nodes[t]; i++) {
            uint64_t w = words[(size_t)t * stride + i];
            WR(FOREST_ADDR, TAUFLOW_SET(FOREST_ADDR, NODE, i) | TAUFLOW_SET(FOREST_ADDR, TREE, t));
            WR(FOREST_DATA_LO, TAUFLOW_SET(FOREST_DATA_LO, BITS, w));
            WR(FOREST_DATA_HI, TAUFLOW_SET(FOREST_DATA_HI, BITS, w >> lo_bits));
        }
    }
    if (TAUFLOW_GET(RD(STATUS), STATUS, FOREST_DROPPED))
        return TAUFLOW_EDROPPED;
    if (commit)
        tauflow_commit_forest(dev);
    return TAUFLOW_OK;
}

int tauflow_wait_commit(tauflow_dev_t *dev, unsigned long max_polls)
{
    unsigned long k;
    for (k = 0; k < max_polls; k++) {
        if (!TAUFLOW_GET(RD(FOREST_STATUS), FOREST_STATUS, PENDING))
            return TAUFLOW_OK;
        tauflow_idle(dev);
    }
    return TAUFLOW_ETIMEOUT;
}

int tauflow_wait_frame(tauflow_dev_t *dev, uint32_t frames, unsigned long max_polls)
{
    unsigned long k;
    uint32_t start = TAUFLOW_GET(RD(FRAMES_OUT), FRAMES_OUT, COUNT);
    for (k = 0; k < max_polls; k++) {
        uint32_t now = TAUFLOW_GET(RD(FRAMES_OUT), FRAMES_OUT, COUNT);
        if ((uint32_t)(now - start) >= frames)
            return TAUFLOW_OK;
        tauflow_idle(dev);
    }
    return TAUFLOW_ETIMEOUT;
}

void tauflow_enable_irq(tauflow_dev_t *dev, uint32_t mask)
{
    WR(IRQ_ENABLE, mask & TAUFLOW_IRQ_ALL);
}

uint32_t tauflow_irq_pending(tauflow_dev_t *dev)
{
    return RD(IRQ_PENDING);
}

void tauflow_clear_irq(tauflow_dev_t *dev, uint32_t mask)
{
    WR(IRQ_PENDING, mask & TAUFLOW_IRQ_ALL);
}
