/* Linux back end of the C driver: the core's register window mapped from a UIO device
 * (/dev/uioN, the core bound to generic-uio; its interrupt through tauflow_wait_irq) or
 * from /dev/mem at a physical address. */
#ifndef TAUFLOW_IO_LINUX_H
#define TAUFLOW_IO_LINUX_H

#include <stdint.h>

#include "tauflow_drv.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Map `path` (a UIO device, map 0) from offset 0. */
int tauflow_open_uio(tauflow_dev_t *dev, const char *path);
/* Map the window at physical address `base` of `path` (NULL: "/dev/mem"). */
int tauflow_open_devmem(tauflow_dev_t *dev, const char *path, uint64_t base);
void tauflow_close(tauflow_dev_t *dev);
/* UIO: unmask the interrupt and wait up to timeout_ms (-1: forever) for it. */
int tauflow_wait_irq(tauflow_dev_t *dev, int timeout_ms);

#ifdef __cplusplus
}
#endif

#endif /* TAUFLOW_IO_LINUX_H */
