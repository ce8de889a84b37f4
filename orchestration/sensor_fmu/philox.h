/* Philox4x32-10 (Salmon, Moraes, Dror, Shaw, "Parallel random numbers: as easy as 1, 2, 3",
 * SC'11) and the transforms the sensor unit uses. Counter-based: the four output words are a
 * pure function of (counter, key), so reading k of sensor i is the same whatever ran before.
 * Known answers (Random123 kat_vectors) are checked in tests/orchestration/test_sensor_fmu.py. */
#ifndef LATENTGUST_PHILOX_H
#define LATENTGUST_PHILOX_H
#include <math.h>
#include <stdint.h>

#define PHILOX_M0 0xD2511F53u
#define PHILOX_M1 0xCD9E8D57u
#define PHILOX_W0 0x9E3779B9u
#define PHILOX_W1 0xBB67AE85u

static inline void philox4x32_10(const uint32_t ctr[4], const uint32_t key[2], uint32_t out[4]) {
    uint32_t c0 = ctr[0], c1 = ctr[1], c2 = ctr[2], c3 = ctr[3], k0 = key[0], k1 = key[1];
    for (int r = 0; r < 10; r++) {
        if (r > 0) { k0 += PHILOX_W0; k1 += PHILOX_W1; }
        uint64_t p0 = (uint64_t)PHILOX_M0 * c0, p1 = (uint64_t)PHILOX_M1 * c2;
        uint32_t n0 = (uint32_t)(p1 >> 32) ^ c1 ^ k0, n2 = (uint32_t)(p0 >> 32) ^ c3 ^ k1;
        c0 = n0; c1 = (uint32_t)p1; c2 = n2; c3 = (uint32_t)p0;
    }
    out[0] = c0; out[1] = c1; out[2] = c2; out[3] = c3;
}

/* u1 in (0, 1] from 53 bits of (w0, w1): never 0, so log(u1) is finite (|z| <= 8.57). */
static inline double philox_open_unit(uint32_t w0, uint32_t w1) {
    uint64_t m = ((uint64_t)w0 << 21) ^ (uint64_t)(w1 >> 11);
    return (double)(m + 1) * 0x1p-53;
}

/* u in [0, 1) from one word. */
static inline double philox_unit(uint32_t w) { return (double)w * 0x1p-32; }

/* One standard normal by Box–Muller (the cosine branch): z = sqrt(-2 ln u1) cos(2 pi u2),
 * u1 from words 0-1, u2 from word 2; word 3 is left for the caller (the dropout draw). */
static inline double philox_normal(const uint32_t w[4]) {
    const double two_pi = 6.283185307179586476925286766559;
    return sqrt(-2.0 * log(philox_open_unit(w[0], w[1]))) * cos(two_pi * philox_unit(w[2]));
}
#endif
