/*
 * An external controller in C: a PD law with inertia feed-forward closes the loop on
 * fuzzyloop's motor through the peer helper (fuzzyloop_peer.h, docs/interop.md
 * "Writing a controller").
 *
 *     fuzzyloop run --controller external --instance demo &
 *     ./pd_controller --instance demo
 *
 * u = J ddq_d - Kd (dq - dq_d) - Kp (q - q_d), clamped to +-u_max. With Kp = K Lambda =
 * 2 N m/rad and Kd = J Lambda + K = 0.146 N m s/rad (Lambda = 20 1/s, K = 0.1 N m s/rad,
 * J = 0.0023 kg m^2) this is the paper's baseline law (5.5) written as a PD: no friction
 * compensation, so it reaches the baseline's RMS error (about 0.13 rad), as the Rust and
 * Python examples do. Exits 0 after the plant's END_OF_RUN state.
 *
 * Build: see clients/c/README.md.
 */
#include "fuzzyloop_peer.h"

#include <getopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct pd {
    fuzzyloop_peer_reference_t *reference;
    double kp, kd, inertia, u_max;
};

static double clamp(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* Called once per state, on the loop's thread: no allocation, no I/O. */
static int on_state(void *user, const fuzzyloop_peer_state_t *x, fuzzyloop_peer_command_t *cmd) {
    struct pd *pd = user;
    fuzzyloop_peer_desired_t d;
    if (fuzzyloop_peer_reference_at(pd->reference, x->k, &d) != FUZZYLOOP_PEER_OK) {
        return 1; /* the safe answer */
    }
    for (uint32_t j = 0; j < x->n; j++) {
        double u = pd->inertia * d.acceleration[j] - pd->kd * (x->velocity[j] - d.velocity[j]) -
                   pd->kp * (x->position[j] - d.position[j]);
        cmd->u[j] = clamp(u, -pd->u_max, pd->u_max);
        cmd->desired_position[j] = d.position[j];
        cmd->desired_velocity[j] = d.velocity[j];
    }
    return 0;
}

static void usage(FILE *to) {
    fprintf(to,
            "PD controller for a fuzzyloop motor (an external controller in C)\n\n"
            "usage: pd_controller [--instance NAME] [--config FILE] [--kp X] [--kd X]\n"
            "                     [--inertia X] [--u-max X] [--timeout S] [--dof N] [--no-rt]\n\n"
            "  --instance NAME  instance of the run (default fuzzyloop)\n"
            "  --config FILE    the run's config (period, trajectory); paper defaults if absent\n"
            "  --kp X           proportional gain [N m/rad] (default 2)\n"
            "  --kd X           derivative gain [N m s/rad] (default 0.146)\n"
            "  --inertia X      J of the feed-forward [kg m^2] (default 0.0023)\n"
            "  --u-max X        output limit [N m] (default 5)\n"
            "  --timeout S      seconds to wait for the plant's first state (default 30)\n"
            "  --dof N          n this controller is built for (default 1)\n"
            "  --no-rt          do not apply the config's controller real-time settings\n");
}

static int number(const char *opt, const char *text, double *out) {
    char *end = NULL;
    *out = strtod(text, &end);
    if (end == text || *end != '\0') {
        fprintf(stderr, "pd_controller: %s %s is not a number\n", opt, text);
        return 0;
    }
    return 1;
}

int main(int argc, char **argv) {
    static const struct option longs[] = {
        {"instance", required_argument, 0, 'i'}, {"config", required_argument, 0, 'c'},
        {"kp", required_argument, 0, 'p'},       {"kd", required_argument, 0, 'd'},
        {"inertia", required_argument, 0, 'j'},  {"u-max", required_argument, 0, 'u'},
        {"timeout", required_argument, 0, 't'},  {"dof", required_argument, 0, 'n'},
        {"no-rt", no_argument, 0, 'r'},          {"help", no_argument, 0, 'h'},
        {0, 0, 0, 0}};
    fuzzyloop_peer_options_t opts = {
        .instance = "fuzzyloop", .config_path = NULL, .n = 1, .plant_timeout_s = 30.0,
        .apply_realtime = 1};
    struct pd pd = {.reference = NULL, .kp = 2.0, .kd = 0.146, .inertia = 0.0023, .u_max = 5.0};
    double dof = 1.0;
    int c, ok = 1;
    while ((c = getopt_long(argc, argv, "h", longs, NULL)) != -1) {
        switch (c) {
        case 'i': opts.instance = optarg; break;
        case 'c': opts.config_path = optarg; break;
        case 'p': ok &= number("--kp", optarg, &pd.kp); break;
        case 'd': ok &= number("--kd", optarg, &pd.kd); break;
        case 'j': ok &= number("--inertia", optarg, &pd.inertia); break;
        case 'u': ok &= number("--u-max", optarg, &pd.u_max); break;
        case 't': ok &= number("--timeout", optarg, &opts.plant_timeout_s); break;
        case 'n': ok &= number("--dof", optarg, &dof); break;
        case 'r': opts.apply_realtime = 0; break;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return 2;
        }
    }
    if (!ok || optind < argc) {
        if (optind < argc) fprintf(stderr, "pd_controller: unexpected argument %s\n", argv[optind]);
        usage(stderr);
        return 2;
    }
    opts.n = (uint32_t)dof;

    double period = 0.0;
    if (fuzzyloop_peer_config_number(opts.config_path, "timing.period", &period) != FUZZYLOOP_PEER_OK) {
        fprintf(stderr, "pd_controller: %s\n", fuzzyloop_peer_last_error());
        return 1;
    }
    pd.reference = fuzzyloop_peer_reference_new(opts.config_path, opts.n);
    if (pd.reference == NULL) {
        fprintf(stderr, "pd_controller: %s\n", fuzzyloop_peer_last_error());
        return 1;
    }
    fprintf(stderr, "pd_controller: instance %s, n = %u, period %g s, Kp %g, Kd %g\n",
            opts.instance, opts.n, period, pd.kp, pd.kd);

    fuzzyloop_peer_stats_t s;
    int rc = fuzzyloop_peer_run_controller(&opts, on_state, &pd, &s);
    fuzzyloop_peer_reference_free(pd.reference);
    if (rc != FUZZYLOOP_PEER_OK) {
        fprintf(stderr, "pd_controller: %s\n", fuzzyloop_peer_last_error());
        return 1;
    }
    fprintf(stderr,
            "pd_controller: %llu commands, %llu safe answers, refused %llu (header) %llu "
            "(foreign) %llu (stale), %llu skipped\n",
            (unsigned long long)s.commands, (unsigned long long)s.safe_answers,
            (unsigned long long)s.refused_header, (unsigned long long)s.refused_foreign,
            (unsigned long long)s.refused_stale, (unsigned long long)s.skipped);
    return 0;
}
