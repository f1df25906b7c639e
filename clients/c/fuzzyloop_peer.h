/*
 * fuzzyloop peer helper for C and C++: write an external controller as one callback.
 *
 * You write on_state (x_k in, u_k out); fuzzyloop_peer_run_controller does the rest, by the
 * rules of docs/interop.md "Writing a controller": it joins the instance as its controller,
 * waits for each state, checks its header (sample version, n), binds to the first plant that
 * publishes and refuses (and counts) any other, answers non-finite states with u = 0 without
 * calling you, stamps the command's header, times and COMMAND_FLAG_EXTERNAL_LAW, publishes
 * it, wakes the plant, and returns 0 after the plant's END_OF_RUN state.
 *
 * Build the library once (static and shared, same iceoryx2 as the loop):
 *     cargo build --release -p fuzzyloop-client-c
 *     -> target/release/libfuzzyloop_client_c.a and .so
 * Then build your program (see clients/c/README.md):
 *     cc -O2 -I clients/c my_controller.c target/release/libfuzzyloop_client_c.a \
 *        -lpthread -ldl -lm -lrt -o my_controller
 *
 * Threading: call the functions of one run from one thread. on_state runs on that thread;
 * it must return within the period (the plant's deadline is t_k + Ts) and should not
 * allocate, lock or block. fuzzyloop_peer_reference_at is allocation-free.
 */
#ifndef FUZZYLOOP_PEER_H
#define FUZZYLOOP_PEER_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Largest n of a state or command here (fuzzyloop's plants have n = 1, 2 or 6). */
#define FUZZYLOOP_PEER_MAX_DOF 6

/* Return codes; fuzzyloop_peer_last_error() says what happened and what to do. */
#define FUZZYLOOP_PEER_OK 0
#define FUZZYLOOP_PEER_ERR_ARGUMENT 1   /* NULL pointer, not UTF-8, unsupported n, unknown key */
#define FUZZYLOOP_PEER_ERR_CONFIG 2     /* the config file cannot be loaded or is invalid */
#define FUZZYLOOP_PEER_ERR_IPC 3        /* joining or publishing failed (another controller
                                           runs; the loop's n or sample version differs) */
#define FUZZYLOOP_PEER_ERR_NO_PLANT 4   /* no plant published within plant_timeout_s */
#define FUZZYLOOP_PEER_ERR_PLANT_LOST 5 /* the plant went silent without END_OF_RUN */
#define FUZZYLOOP_PEER_ERR_INTERNAL 6   /* a bug in the library (please report the message) */

/* x_k as the plant measured it; entries past n are 0. */
typedef struct {
    uint64_t k;          /* period index (t_k = t_0 + k Ts on the plant's clock) */
    uint64_t t_tick_ns;  /* scheduled tick t_k, CLOCK_MONOTONIC [ns] */
    uint32_t flags;      /* FUZZYLOOP_STATE_FLAG_* of fuzzyloop.h */
    uint32_t n;          /* degrees of freedom */
    double position[FUZZYLOOP_PEER_MAX_DOF]; /* q_k [rad] */
    double velocity[FUZZYLOOP_PEER_MAX_DOF]; /* dq_k [rad/s] */
} fuzzyloop_peer_state_t;

/* u_k and the reference it tracked; zeroed before each call of on_state. */
typedef struct {
    double u[FUZZYLOOP_PEER_MAX_DOF];                /* [N m] */
    double desired_position[FUZZYLOOP_PEER_MAX_DOF]; /* q_d(t_k) [rad]: the tracking error is q - this */
    double desired_velocity[FUZZYLOOP_PEER_MAX_DOF]; /* dq_d(t_k) [rad/s] */
} fuzzyloop_peer_command_t;

/* q_d, dq_d, ddq_d at t_k. */
typedef struct {
    double position[FUZZYLOOP_PEER_MAX_DOF];
    double velocity[FUZZYLOOP_PEER_MAX_DOF];
    double acceleration[FUZZYLOOP_PEER_MAX_DOF];
} fuzzyloop_peer_desired_t;

typedef struct {
    const char *instance;    /* NULL: "fuzzyloop" (`fuzzyloop run --instance`) */
    const char *config_path; /* the run's config; NULL: the paper defaults */
    uint32_t n;              /* degrees of freedom; 0: the config's */
    double plant_timeout_s;  /* wait for the first state; <= 0: 30 s */
    int apply_realtime;      /* nonzero: apply the config's controller real-time settings
                                (SCHED_FIFO priority, CPU, mlock, PM QoS) first, best effort */
} fuzzyloop_peer_options_t;

typedef struct {
    uint64_t commands;        /* commands published */
    uint64_t safe_answers;    /* answered with u = 0 (non-finite state or answer, or nonzero return) */
    uint64_t refused_header;  /* states of another sample version or n */
    uint64_t refused_foreign; /* states of a publisher other than the bound plant */
    uint64_t refused_stale;   /* states older than one already answered */
    uint64_t skipped;         /* states dropped because a newer one was queued */
} fuzzyloop_peer_stats_t;

/* The law: fill *cmd for *x and return 0. A nonzero return, or a non-finite value in *cmd,
 * sends the safe answer u = 0 instead (counted in safe_answers). */
typedef int (*fuzzyloop_peer_on_state_fn)(void *user, const fuzzyloop_peer_state_t *x,
                                          fuzzyloop_peer_command_t *cmd);

/* Run on_state as the instance's controller until the plant's END_OF_RUN state (returns
 * FUZZYLOOP_PEER_OK) or a failure (a FUZZYLOOP_PEER_ERR_*). stats may be NULL. */
int fuzzyloop_peer_run_controller(const fuzzyloop_peer_options_t *opts,
                                  fuzzyloop_peer_on_state_fn on_state, void *user,
                                  fuzzyloop_peer_stats_t *stats);

/* The run's reference q_d, computed from the config as fuzzyloop's own controller does. */
typedef struct fuzzyloop_peer_reference fuzzyloop_peer_reference_t;
/* NULL on failure (see fuzzyloop_peer_last_error). config_path NULL: paper defaults; n 0: the config's. */
fuzzyloop_peer_reference_t *fuzzyloop_peer_reference_new(const char *config_path, uint32_t n);
/* q_d, dq_d, ddq_d at period k (k not smaller than the previous call's, or it restarts). */
int fuzzyloop_peer_reference_at(fuzzyloop_peer_reference_t *r, uint64_t k,
                                fuzzyloop_peer_desired_t *out);
void fuzzyloop_peer_reference_free(fuzzyloop_peer_reference_t *r);

/* The number at a dotted key of the config (after defaults), e.g. "timing.period". */
int fuzzyloop_peer_config_number(const char *config_path, const char *key, double *out);

/* This thread's last failure message ("" after a success); valid until the next call. */
const char *fuzzyloop_peer_last_error(void);

#ifdef __cplusplus
}
#endif

#endif /* FUZZYLOOP_PEER_H */
