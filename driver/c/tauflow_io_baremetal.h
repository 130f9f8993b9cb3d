/* Bare-metal back end of the C driver: the core's AXI4-Lite window at a physical
 * address, accessed as volatile 32-bit words. */
#ifndef TAUFLOW_IO_BAREMETAL_H
#define TAUFLOW_IO_BAREMETAL_H

#include <stdint.h>

#include "tauflow_drv.h"

#ifdef __cplusplus
extern "C" {
#endif

void tauflow_init(tauflow_dev_t *dev, uintptr_t base);

#ifdef __cplusplus
}
#endif

#endif /* TAUFLOW_IO_BAREMETAL_H */
