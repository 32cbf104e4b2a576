/* The machine's own floor, below Python: an absolute-deadline 1 kHz loop in C (cyclictest-style).
 * usage: cyclic PRIORITY TICKS -> "p50 p99 max" wake-up lateness in microseconds.
 * Built and run by benchmarks/floors.py when a C compiler is there. */
#include <time.h>
#include <stdio.h>
#include <sched.h>
#include <stdlib.h>
#include <sys/mman.h>
static long long ns(struct timespec t) { return t.tv_sec * 1000000000LL + t.tv_nsec; }
static int cmp(const void *a, const void *b) { long long x = *(const long long *)a, y = *(const long long *)b; return x < y ? -1 : x > y; }
int main(int argc, char **argv) {
    int prio = argc > 1 ? atoi(argv[1]) : 0, n = argc > 2 ? atoi(argv[2]) : 5000;
    long long *lat = malloc(sizeof(long long) * n);
    if (prio) { struct sched_param p = {.sched_priority = prio}; sched_setscheduler(0, SCHED_FIFO, &p); mlockall(MCL_CURRENT | MCL_FUTURE); }
    struct timespec t, now;
    clock_gettime(CLOCK_MONOTONIC, &t);
    for (int k = 0; k < n; k++) {
        t.tv_nsec += 1000000;
        if (t.tv_nsec >= 1000000000) { t.tv_nsec -= 1000000000; t.tv_sec++; }
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, 0);
        clock_gettime(CLOCK_MONOTONIC, &now);
        lat[k] = ns(now) - ns(t);
    }
    qsort(lat, n, sizeof(long long), cmp);
    printf("%.2f %.2f %.2f\n", lat[n / 2] / 1e3, lat[n * 99 / 100] / 1e3, lat[n - 1] / 1e3);
    return 0;
}
