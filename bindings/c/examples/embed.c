/* A C host embedding confluent: makes a tissue, steps it, pushes it with a host
 * force, reads positions and shape indices back, computes forces of its own
 * arrays, and checks that every error comes back as a status and a message.
 * Prints "N passed, M failed" and exits non-zero on any failure. */
#include "confluent.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int passed, failed;

static void check(int ok, const char *what, const char *detail) {
    if (ok) {
        passed++;
    } else {
        failed++;
        fprintf(stderr, "embed: FAILED: %s (%s)\n", what, detail ? detail : "");
    }
}

/* The shortest signed difference of two coordinates on a periodic side l. */
static double periodic(double d, double l) { return d - l * floor(d / l + 0.5); }

int main(void) {
    char err[512];
    /* Passive cells (no propulsion, no noise) with per-cell disorder, so that a
     * push is the only thing that moves the tissue as a whole, and p0 is the
     * host's to set. */
    const char *scene =
        "[tissue]\ncells = 64\n"
        "[motility]\nv0 = 0.0\n"
        "[disorder]\nkind = \"cell\"\nsigma = 0.05\n"
        "[run]\nrelax_steps = 100\nsteps = 200\ndt = 0.01\n";
    ConfluentSim *sim = NULL;
    ConfluentStatus s = confluent_sim_new(scene, &sim, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK && sim != NULL, "confluent_sim_new", err);
    if (sim == NULL) return 1;
    size_t n = confluent_sim_cells(sim);
    check(n == 64, "64 cells", NULL);
    double *x0 = malloc(n * sizeof *x0), *y0 = malloc(n * sizeof *y0);
    double *x1 = malloc(n * sizeof *x1), *y1 = malloc(n * sizeof *y1);
    double *fx = malloc(n * sizeof *fx), *fy = malloc(n * sizeof *fy);
    double *p0 = malloc(n * sizeof *p0);

    s = confluent_sim_step(sim, 100, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK && confluent_sim_steps_done(sim) == 100, "relaxation steps", err);
    check(confluent_sim_time(sim) == 0.0, "production starts at t = 0", NULL);

    /* Push every cell by 0.5 along x for one step: relaxed, the tissue's own forces
     * nearly vanish and sum to zero, so its mean moves by dt * mobility * 0.5. */
    s = confluent_sim_positions(sim, x0, y0, n, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK, "positions", err);
    for (size_t i = 0; i < n; i++) { fx[i] = 0.5; fy[i] = 0.0; }
    s = confluent_sim_add_force(sim, fx, fy, n, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK, "add_force", err);
    s = confluent_sim_step(sim, 1, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK, "pushed step", err);
    confluent_sim_positions(sim, x1, y1, n, err, sizeof err);
    double l = sqrt((double)n), mx = 0.0, my = 0.0;
    for (size_t i = 0; i < n; i++) {
        mx += periodic(x1[i] - x0[i], l) / (double)n;
        my += periodic(y1[i] - y0[i], l) / (double)n;
    }
    char detail[640];
    snprintf(detail, sizeof detail, "mean move %.17g, %.17g", mx, my);
    check(fabs(mx - 0.005) < 1e-9 && fabs(my) < 1e-9, "the push moves the tissue by dt * 0.5", detail);

    /* Shape indices out, changed, in, out again. */
    s = confluent_sim_p0(sim, p0, n, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK && fabs(p0[0] - 3.85) < 0.5, "p0 out", err);
    for (size_t i = 0; i < n; i++) p0[i] = 3.7 + 0.2 * (double)i / (double)n;
    s = confluent_sim_set_p0(sim, p0, n, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK, "set_p0", err);
    memset(p0, 0, n * sizeof *p0);
    confluent_sim_p0(sim, p0, n, err, sizeof err);
    check(p0[n - 1] == 3.7 + 0.2 * (double)(n - 1) / (double)n, "p0 kept", NULL);

    /* To the end of the run, then one step too many. */
    s = confluent_sim_step(sim, 1000000, err, sizeof err);
    check(s == CONFLUENT_STATUS_OK && confluent_sim_steps_done(sim) == confluent_sim_total_steps(sim), "to the end", err);
    s = confluent_sim_step(sim, 1, err, sizeof err);
    check(s == CONFLUENT_STATUS_STEP && strstr(err, "finished") != NULL, "a finished run refuses to step", err);

    /* The error paths: each a status and a message, never a crash. */
    s = confluent_sim_positions(sim, x0, y0, n - 1, err, sizeof err);
    check(s == CONFLUENT_STATUS_INVALID_ARGUMENT && strstr(err, "63 values for 64 cells"), "wrong length", err);
    s = confluent_sim_positions(sim, NULL, y0, n, err, sizeof err);
    check(s == CONFLUENT_STATUS_INVALID_ARGUMENT && strstr(err, "x is NULL"), "NULL array", err);
    s = confluent_sim_step(NULL, 1, err, sizeof err);
    check(s == CONFLUENT_STATUS_INVALID_ARGUMENT && strstr(err, "sim is NULL"), "NULL handle", err);
    fx[3] = NAN;
    s = confluent_sim_add_force(sim, fx, fy, n, err, sizeof err);
    check(s == CONFLUENT_STATUS_INVALID_ARGUMENT && strstr(err, "fx[3]"), "non-finite force", err);
    p0[0] = -1.0;
    s = confluent_sim_set_p0(sim, p0, n, err, sizeof err);
    check(s == CONFLUENT_STATUS_STEP && strstr(err, "negative"), "negative p0", err);
    confluent_sim_free(sim);

    ConfluentSim *bad = (ConfluentSim *)1;
    s = confluent_sim_new("[tissue]\ncells = 4\n", &bad, err, sizeof err);
    check(s == CONFLUENT_STATUS_SCENE && bad == NULL && strstr(err, "tissue.cells"), "a bad scene names the key", err);
    s = confluent_sim_new("[tissue\n", &bad, err, sizeof err);
    check(s == CONFLUENT_STATUS_SCENE && bad == NULL, "malformed TOML", err);
    char tiny[8];
    s = confluent_sim_new("[tissue]\ncells = 4\n", &bad, tiny, sizeof tiny);
    check(s == CONFLUENT_STATUS_SCENE && strlen(tiny) == sizeof tiny - 1, "a short buffer holds a cut, terminated message", tiny);

    /* The stateless forces call on a hexagonal lattice of 8 x 8 cells of area 1:
     * every cell a regular hexagon, forces zero to rounding. */
    size_t m = 64;
    double ax = sqrt(2.0 / sqrt(3.0)), ay = ax * sqrt(3.0) / 2.0;
    double *hx = malloc(m * sizeof *hx), *hy = malloc(m * sizeof *hy), *hp = malloc(m * sizeof *hp);
    double *area = malloc(m * sizeof *area), *perim = malloc(m * sizeof *perim);
    double *gx = malloc(m * sizeof *gx), *gy = malloc(m * sizeof *gy), energy = -1.0;
    for (size_t i = 0; i < m; i++) {
        size_t r = i / 8, c = i % 8;
        hx[i] = ((double)c + 0.5 * (double)(r % 2)) * ax;
        hy[i] = (double)r * ay;
        hp[i] = 3.8;
    }
    s = confluent_forces(hx, hy, hp, m, 8 * ax, 8 * ay, 1.0, 1.0, 1.0, area, perim, gx, gy, &energy, err, sizeof err);
    double worst = 0.0;
    for (size_t i = 0; i < m; i++) worst = fmax(worst, fmax(fabs(gx[i]), fabs(area[i] - 1.0)));
    snprintf(detail, sizeof detail, "%s; worst %.3g", err, worst);
    check(s == CONFLUENT_STATUS_OK && worst < 1e-12 && energy >= 0.0, "forces of a hexagonal lattice", detail);
    hx[9] = hx[2];
    hy[9] = hy[2];
    s = confluent_forces(hx, hy, hp, m, 8 * ax, 8 * ay, 1.0, 1.0, 1.0, area, perim, gx, gy, &energy, err, sizeof err);
    check(s == CONFLUENT_STATUS_FORCES && strstr(err, "cells 2 and 9 coincide"), "coincident cells", err);
    s = confluent_forces(hx, hy, hp, m, 8 * ax, 8 * ay, -1.0, 1.0, 1.0, area, perim, gx, gy, &energy, err, sizeof err);
    check(s == CONFLUENT_STATUS_FORCES && strstr(err, "ka must be"), "negative modulus", err);
    s = confluent_forces(hx, hy, hp, m, 8 * ax, 8 * ay, 1.0, 1.0, 1.0, area, perim, gx, gy, NULL, NULL, 0);
    check(s == CONFLUENT_STATUS_INVALID_ARGUMENT, "NULL energy, NULL error buffer", NULL);

    free(x0); free(y0); free(x1); free(y1); free(fx); free(fy); free(p0);
    free(hx); free(hy); free(hp); free(area); free(perim); free(gx); free(gy);
    printf("embed: %d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
