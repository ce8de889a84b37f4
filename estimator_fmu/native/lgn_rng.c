/* Counter-based random numbers: Philox4x32-10 (Salmon, Moraes, Dror, Shaw, SC'11) and the
 * Box–Muller normal transform. A draw is addressed by (seed, cycle k, purpose, index), so it
 * does not depend on how many numbers were drawn before (docs/native-estimator.md). */
#include <math.h>

#include "lgn.h"

#define PHILOX_M0 0xD2511F53u
#define PHILOX_M1 0xCD9E8D57u
#define PHILOX_W0 0x9E3779B9u
#define PHILOX_W1 0xBB67AE85u

void lgn_philox4x32(const uint32_t ctr[4], const uint32_t key[2], uint32_t out[4]) {
    uint32_t c0 = ctr[0], c1 = ctr[1], c2 = ctr[2], c3 = ctr[3], k0 = key[0], k1 = key[1];
    for (int r = 0; r < 10; ++r) {
        if (r) {
            k0 += PHILOX_W0;
            k1 += PHILOX_W1;
        }
        uint64_t p0 = (uint64_t)PHILOX_M0 * c0, p1 = (uint64_t)PHILOX_M1 * c2;
        uint32_t hi0 = (uint32_t)(p0 >> 32), lo0 = (uint32_t)p0, hi1 = (uint32_t)(p1 >> 32), lo1 = (uint32_t)p1;
        c0 = hi1 ^ c1 ^ k0;
        c1 = lo1;
        c2 = hi0 ^ c3 ^ k1;
        c3 = lo0;
    }
    out[0] = c0; out[1] = c1; out[2] = c2; out[3] = c3;
}

/* Block b of stream (seed, k, purpose): Philox with key (seed low, seed high) and counter
 * (b low, b high, k, purpose) gives words x0..x3; u1 = (((x0<<32|x1) >> 11) + 0.5) 2^-53 in (0, 1),
 * u2 = ((x2<<32|x3) >> 11) 2^-53 in [0, 1); normals 2b, 2b+1 = sqrt(-2 ln u1) (cos, sin)(2 pi u2). */
void lgn_normals(uint64_t seed, uint32_t k, uint32_t purpose, size_t count, double *z) {
    const uint32_t key[2] = {(uint32_t)seed, (uint32_t)(seed >> 32)};
    const double two_pi = 6.283185307179586476925286766559, ulp = 1.0 / 9007199254740992.0;
    for (size_t b = 0; 2 * b < count; ++b) {
        uint32_t ctr[4] = {(uint32_t)b, (uint32_t)((uint64_t)b >> 32), k, purpose}, x[4];
        lgn_philox4x32(ctr, key, x);
        double u1 = ((double)(((uint64_t)x[0] << 32 | x[1]) >> 11) + 0.5) * ulp;
        double u2 = (double)(((uint64_t)x[2] << 32 | x[3]) >> 11) * ulp;
        double rad = sqrt(-2.0 * log(u1)), ang = two_pi * u2;
        z[2 * b] = rad * cos(ang);
        if (2 * b + 1 < count) z[2 * b + 1] = rad * sin(ang);
    }
}
