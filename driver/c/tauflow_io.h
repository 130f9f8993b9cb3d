/* The one register-access function pair of the C driver (and the poll pause), defined
 * by each back end: tauflow_io_baremetal.c, tauflow_io_linux.c, a simulation shim.
 * Offsets are byte offsets into the core's AXI4-Lite window, multiples of 4. */
#ifndef TAUFLOW_IO_H
#define TAUFLOW_IO_H

#include <stdint.h>

#include "tauflow_drv.h"

#ifdef __cplusplus
extern "C" {
#endif

uint32_t tauflow_reg_read(tauflow_dev_t *dev, uint32_t offset);
void tauflow_reg_write(tauflow_dev_t *dev, uint32_t offset, uint32_t value);
/* Let one poll interval pass (the waits call it between reads). */
void tauflow_idle(tauflow_dev_t *dev);

#ifdef __cplusplus
}
#endif

#endif /* TAUFLOW_IO_H */
