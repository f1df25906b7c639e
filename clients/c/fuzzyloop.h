/*
 * fuzzyloop wire contract for C and C++ clients (docs/interop.md): the iceoryx2 payload
 * layouts of the state, command and status services, their type names, flag bits and QoS.
 * Checked against the Rust structs by tests/wire_contract.rs (gcc, offsetof/sizeof per field).
 *
 * The samples are const-generic in N (degrees of freedom) on the Rust side; here
 * FUZZYLOOP_DEFINE_SAMPLES(N) defines fuzzyloop_state_sample_nN_t and
 * fuzzyloop_command_sample_nN_t, done below for N = 1 (motor), 2 (arm) and 6 (chain).
 */
#ifndef FUZZYLOOP_H
#define FUZZYLOOP_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define FUZZYLOOP_STATIC_ASSERT static_assert
extern "C" {
#else
#define FUZZYLOOP_STATIC_ASSERT _Static_assert
#endif

/* Sample version: header.version and part of every type name. */
#define FUZZYLOOP_SAMPLE_VERSION 2u

/* Service names: "fuzzyloop/<instance>/" suffix. */
#define FUZZYLOOP_SERVICE_STATE "state"
#define FUZZYLOOP_SERVICE_COMMAND "command"
#define FUZZYLOOP_SERVICE_STATUS "status"
#define FUZZYLOOP_SERVICE_STATE_EVENT "state-event"
#define FUZZYLOOP_SERVICE_COMMAND_EVENT "command-event"

/* iceoryx2 type names (N as a decimal literal, e.g. FUZZYLOOP_STATE_TYPE_NAME(1)). */
#define FUZZYLOOP_STR_(x) #x
#define FUZZYLOOP_STR(x) FUZZYLOOP_STR_(x)
#define FUZZYLOOP_STATE_TYPE_NAME(N) "fuzzyloop/StateSample/v2/n" FUZZYLOOP_STR(N)
#define FUZZYLOOP_COMMAND_TYPE_NAME(N) "fuzzyloop/CommandSample/v2/n" FUZZYLOOP_STR(N)
#define FUZZYLOOP_STATUS_TYPE_NAME "fuzzyloop/LoopStatus/v2"

/* QoS the loop creates its publish-subscribe services with (request no more). */
#define FUZZYLOOP_MAX_PUBLISHERS 1
#define FUZZYLOOP_MAX_SUBSCRIBERS 8
#define FUZZYLOOP_MAX_NODES 16
#define FUZZYLOOP_MAX_BORROWED_SAMPLES 2
#define FUZZYLOOP_HISTORY_SIZE 0
#define FUZZYLOOP_MIN_STREAM_BUFFER 16 /* state/command buffer: ipc.logger_buffer, >= 16 */
#define FUZZYLOOP_STATUS_BUFFER 4

/* StateSample.flags */
#define FUZZYLOOP_STATE_FLAG_COMMAND_MISSED 1u
#define FUZZYLOOP_STATE_FLAG_SAFE_STATE 2u
#define FUZZYLOOP_STATE_FLAG_DRIVE_LIMITED 4u
#define FUZZYLOOP_STATE_FLAG_COMMAND_REFUSED 8u
#define FUZZYLOOP_STATE_FLAG_SUBSTEP_BUDGET 16u
#define FUZZYLOOP_STATE_FLAG_PLANT_FAULT 32u
#define FUZZYLOOP_STATE_FLAG_VELOCITY_NOT_SENT 64u
#define FUZZYLOOP_STATE_FLAG_SENSOR_MODEL 128u
#define FUZZYLOOP_STATE_FLAG_FOREIGN_COMMAND 256u
#define FUZZYLOOP_STATE_FLAG_END_OF_RUN 512u
#define FUZZYLOOP_STATE_FLAG_TICK_OVERDUE 1024u
/* CommandSample.flags */
#define FUZZYLOOP_COMMAND_FLAG_SATURATED 1u
#define FUZZYLOOP_COMMAND_FLAG_OVER_GAIN_LIMIT 2u
#define FUZZYLOOP_COMMAND_FLAG_SAFE_ANSWER 4u
#define FUZZYLOOP_COMMAND_FLAG_ADAPTATION_FROZEN 8u
#define FUZZYLOOP_COMMAND_FLAG_EXTERNAL_LAW 16u

/* Common head of every sample. Times: CLOCK_MONOTONIC ns. */
typedef struct fuzzyloop_sample_header {
    uint32_t version;      /* FUZZYLOOP_SAMPLE_VERSION */
    uint32_t dof;          /* N */
    uint64_t seq;          /* period index k */
    uint64_t t_publish_ns; /* ns */
} fuzzyloop_sample_header_t;

FUZZYLOOP_STATIC_ASSERT(sizeof(fuzzyloop_sample_header_t) == 24, "SampleHeader size");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_sample_header_t, version) == 0, "version");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_sample_header_t, dof) == 4, "dof");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_sample_header_t, seq) == 8, "seq");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_sample_header_t, t_publish_ns) == 16, "t_publish_ns");

#define FUZZYLOOP_DEFINE_SAMPLES(N)                                                          \
    typedef struct fuzzyloop_state_sample_n##N {                                             \
        fuzzyloop_sample_header_t header;                                                    \
        uint64_t t_tick_ns;         /* ns, scheduled tick t_k */                             \
        uint64_t t_wake_ns;         /* ns, plant wake-up for t_k */                          \
        double position[N];         /* rad, measured q_k */                                  \
        double velocity[N];         /* rad/s, measured qdot_k */                             \
        double friction[N];         /* N m, F(x_k) (5.4) */                                  \
        double applied_command[N];  /* N m, u applied over [t_{k-1}, t_k) */                 \
        double true_position[N];    /* rad, emulator truth */                                \
        double true_velocity[N];    /* rad/s, emulator truth */                              \
        uint32_t flags;             /* FUZZYLOOP_STATE_FLAG_* */                             \
        uint32_t reserved;          /* 0 */                                                  \
        uint64_t misses_total;      /* deadline misses so far */                             \
        uint64_t compute_ns;        /* ns, plant compute time */                             \
    } fuzzyloop_state_sample_n##N##_t;                                                       \
    FUZZYLOOP_STATIC_ASSERT(sizeof(fuzzyloop_state_sample_n##N##_t) == 64 + 48 * (N),        \
                            "StateSample size");                                             \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, t_tick_ns) == 24, "");  \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, t_wake_ns) == 32, "");  \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, position) == 40, "");   \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, velocity) ==            \
                                40 + 8 * (N), "");                                           \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, friction) ==            \
                                40 + 16 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, applied_command) ==     \
                                40 + 24 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, true_position) ==       \
                                40 + 32 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, true_velocity) ==       \
                                40 + 40 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, flags) ==               \
                                40 + 48 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, reserved) ==            \
                                44 + 48 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, misses_total) ==        \
                                48 + 48 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_state_sample_n##N##_t, compute_ns) ==          \
                                56 + 48 * (N), "");                                          \
    typedef struct fuzzyloop_command_sample_n##N {                                           \
        fuzzyloop_sample_header_t header;                                                    \
        uint64_t t_state_publish_ns;         /* ns, header.t_publish_ns of the state */      \
        uint64_t t_receive_ns;               /* ns, controller had the state */              \
        uint64_t compute_ns;                 /* ns, law compute time */                      \
        uint64_t publish_index;              /* 0, 1, 2, ... per command */                  \
        double command[N];                   /* N m, u_k after the limit */                  \
        double desired_position[N];          /* rad, q_d(t_k) */                             \
        double desired_velocity[N];          /* rad/s, qdot_d(t_k) */                        \
        double filtered_error[N];            /* rad/s, s (4.1) */                            \
        double compensation[N];              /* N m, W0 xi + u_W + u_eps */                  \
        double robust_weight_term[N];        /* N m, u_W (4.23) */                           \
        double robust_approximation_term[N]; /* N m, u_eps (4.24) */                         \
        double weight_bound_estimate;        /* rho_hat_k (4.21) */                          \
        double approximation_bound_estimate; /* eps_hat_k (4.22) */                          \
        double effective_gain;               /* loop gain near s = 0 */                      \
        double gain_limit;                   /* 2 m1 / Ts */                                 \
        uint32_t flags;                      /* FUZZYLOOP_COMMAND_FLAG_* */                  \
        uint32_t skipped_states;             /* states skipped before this one */            \
    } fuzzyloop_command_sample_n##N##_t;                                                     \
    FUZZYLOOP_STATIC_ASSERT(sizeof(fuzzyloop_command_sample_n##N##_t) == 96 + 56 * (N),      \
                            "CommandSample size");                                           \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, t_state_publish_ns) == \
                                24, "");                                                     \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, t_receive_ns) == 32, \
                            "");                                                             \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, compute_ns) == 40, ""); \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, publish_index) == 48, \
                            "");                                                             \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, command) == 56, "");  \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, desired_position) ==  \
                                56 + 8 * (N), "");                                           \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, desired_velocity) ==  \
                                56 + 16 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, filtered_error) ==    \
                                56 + 24 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, compensation) ==      \
                                56 + 32 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, robust_weight_term) == \
                                56 + 40 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t,                       \
                                     robust_approximation_term) == 56 + 48 * (N), "");        \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t,                       \
                                     weight_bound_estimate) == 56 + 56 * (N), "");            \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t,                       \
                                     approximation_bound_estimate) == 64 + 56 * (N), "");     \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, effective_gain) ==    \
                                72 + 56 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, gain_limit) ==        \
                                80 + 56 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, flags) ==             \
                                88 + 56 * (N), "");                                          \
    FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_command_sample_n##N##_t, skipped_states) ==    \
                                92 + 56 * (N), "")

FUZZYLOOP_DEFINE_SAMPLES(1);
FUZZYLOOP_DEFINE_SAMPLES(2);
FUZZYLOOP_DEFINE_SAMPLES(6);

#define FUZZYLOOP_COARSE_BUCKETS 160 /* 20 octaves x 8 from 1 us */

typedef struct fuzzyloop_coarse_histogram {
    uint64_t below;                             /* values below 1 us */
    uint64_t buckets[FUZZYLOOP_COARSE_BUCKETS]; /* [2^o us (1 + s/8), 2^o us (1 + (s+1)/8)) */
    uint64_t above;                             /* values at or above 2^20 us */
    uint64_t max_ns;                            /* ns, largest value */
} fuzzyloop_coarse_histogram_t;

FUZZYLOOP_STATIC_ASSERT(sizeof(fuzzyloop_coarse_histogram_t) == 1304, "CoarseHistogram size");

typedef struct fuzzyloop_loop_status {
    fuzzyloop_sample_header_t header; /* seq = status counter, dof = the plant's N */
    uint64_t ticks;
    uint64_t misses;
    uint64_t safe_state;
    uint64_t safe_state_entries;
    uint64_t refused_commands;
    uint64_t drive_limited_periods;
    uint64_t substep_budget_periods;
    uint64_t planned_ticks;                /* 0 = until stopped */
    fuzzyloop_coarse_histogram_t response; /* state published -> command at the plant */
    fuzzyloop_coarse_histogram_t wakeup;   /* tick wake-up latency */
} fuzzyloop_loop_status_t;

FUZZYLOOP_STATIC_ASSERT(sizeof(fuzzyloop_loop_status_t) == 2696, "LoopStatus size");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_loop_status_t, ticks) == 24, "ticks");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_loop_status_t, planned_ticks) == 80, "planned_ticks");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_loop_status_t, response) == 88, "response");
FUZZYLOOP_STATIC_ASSERT(offsetof(fuzzyloop_loop_status_t, wakeup) == 1392, "wakeup");

#ifdef __cplusplus
}
#endif

#endif /* FUZZYLOOP_H */
