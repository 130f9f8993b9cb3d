/* Linux back end of the C driver (tauflow_io_linux.h): UIO or /dev/mem, mmap. */
#define _DEFAULT_SOURCE
#include "tauflow_io_linux.h"
#include "tauflow_io.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

static int map_window(tauflow_dev_t *dev, const char *path, uint64_t base)
{
    long page = sysconf(_SC_PAGESIZE);
    uint64_t start = base - base % (uint64_t)page;
    size_t skip = (size_t)(base - start);
    void *p;
    dev->fd = open(path, O_RDWR | O_SYNC);
    if (dev->fd < 0)
        return TAUFLOW_EIO;
    p = mmap(0, sizeof(tauflow_t) + skip, PROT_READ | PROT_WRITE, MAP_SHARED, dev->fd,
             (off_t)start);
    if (p == MAP_FAILED) {
        close(dev->fd);
        dev->fd = -1;
        return TAUFLOW_EIO;
    }
    dev->ctx = p;
    dev->length = sizeof(tauflow_t) + skip;
    dev->regs = (volatile uint32_t *)((char *)p + skip);
    return TAUFLOW_OK;
}

int tauflow_open_uio(tauflow_dev_t *dev, const char *path)
{
    return map_window(dev, path, 0);
}

int tauflow_open_devmem(tauflow_dev_t *dev, const char *path, uint64_t base)
{
    return map_window(dev, path ? path : "/dev/mem", base);
}

void tauflow_close(tauflow_dev_t *dev)
{
    if (dev->ctx)
        munmap(dev->ctx, dev->length);
    if (dev->fd >= 0)
        close(dev->fd);
    dev->ctx = 0;
    dev->regs = 0;
    dev->fd = -1;
}

int tauflow_wait_irq(tauflow_dev_t *dev, int timeout_ms)
{
    uint32_t one = 1, count;
    struct pollfd pfd;
    if (write(dev->fd, &one, sizeof one) != (ssize_t)sizeof one)
        return TAUFLOW_EIO;
    pfd.fd = dev->fd;
    pfd.events = POLLIN;
    pfd.revents = 0;
    if (poll(&pfd, 1, timeout_ms) <= 0)
        return TAUFLOW_ETIMEOUT;
    if (read(dev->fd, &count, sizeof count) != (ssize_t)sizeof count)
        return TAUFLOW_EIO;
    return TAUFLOW_OK;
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
    struct timespec ms = {0, 1000000};
    (void)dev;
    nanosleep(&ms, 0);
}
