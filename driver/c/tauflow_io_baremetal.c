/* Bare-metal back end of the C driver: the core's AXI4-Lite window at a physical
 * address (e.g. XPAR_TAUFLOW_0_BASEADDR), read and written as volatile words. */
#include "tauflow_io_baremetal.h"
#include "tauflow_io.h"

void tauflow_init(tauflow_dev_t *dev, uintptr_t base)
{
    dev->regs = (volatile uint32_t *)base;
    dev->length = 0;
    dev->fd = -1;
    dev->ctx = 0;
}

uint32_t tauflow_reg_read(tauflow_dev_t *dev, uint32_t offset)
{
    return dev->regs[offset >> 2];
}

void tauflow_reg_write(tauflow_dev_t *dev, uint32_t offset, uint32_t value)
{
    dev->regs[offset >> 2] = value;
}

void tauflow_idle(tauflow_dev_t *dev)
{
    (void)dev;
}
