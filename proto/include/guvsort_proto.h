/*
 * guvsort_proto.h — the wire types of guvsort for C (C11) and C++ (C++11).
 *
 * Why a hand-written header: labs write acquisition and gate code in C/C++ and must not
 * need a Rust toolchain (or cbindgen) to talk to the sorter. These structs are byte-for-
 * byte the #[repr(C)] types of the Rust crate `guvsort-proto`; the static_asserts below
 * pin every size and offset at compile time, and `tests/c_layout.rs` compares what a C
 * compiler makes of this header with `guvsort_proto::layouts()`, so the two cannot drift
 * apart unnoticed.
 *
 * iceoryx2 matches a payload only by type name, size and alignment — never by fields.
 * Use the GUVSORT_TYPE_NAME_* strings verbatim as the iceoryx2 type name, put
 * GUVSORT_PROTO_VERSION into every message's `version` and reject received messages
 * whose `version` differs. On zenoh, payloads are exactly these structs' bytes.
 *
 * Little-endian only (x86-64, aarch64). Every padding byte is a named _pad field:
 * write it as zero. Enums travel as plain integers of the stated width; treat unknown
 * codes as unknown, not as errors.
 */
#ifndef GUVSORT_PROTO_H
#define GUVSORT_PROTO_H

#include <stdint.h>
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#define GUVSORT_STATIC_ASSERT(c, m) static_assert(c, m)
#else
#include <assert.h>
#define GUVSORT_STATIC_ASSERT(c, m) _Static_assert(c, m)
#endif

/* ---- Constants ------------------------------------------------------------------ */

#define GUVSORT_PROTO_VERSION 2
#define GUVSORT_MAX_POINTS 4096
#define GUVSORT_MAX_CLASSES 8
#define GUVSORT_MAX_REASONS 32
#define GUVSORT_MAX_DROP_REASONS 8
#define GUVSORT_INSTRUMENT_ID_LEN 32
#define GUVSORT_STATUS_MESSAGE_LEN 184
/* Bytes before ContourEvent.points: a trimmed zenoh event payload is this + 4 * n_points. */
#define GUVSORT_CONTOUR_HEADER_LEN 40

/* iceoryx2 type names (exact strings; the version suffix is part of the protocol). */
#define GUVSORT_TYPE_NAME_POINT_U16 "guvsort.PointU16.v2"
#define GUVSORT_TYPE_NAME_MEASUREMENT_INFO "guvsort.MeasurementInfo.v2"
#define GUVSORT_TYPE_NAME_CONTOUR_EVENT "guvsort.ContourEvent.v2"
#define GUVSORT_TYPE_NAME_SORT_DECISION "guvsort.SortDecision.v2"
#define GUVSORT_TYPE_NAME_CLASS_STATS "guvsort.ClassStats.v2"
#define GUVSORT_TYPE_NAME_MODEL_CHANGE "guvsort.ModelChange.v2"
#define GUVSORT_TYPE_NAME_POPULATION_REPORT "guvsort.PopulationReport.v2"
#define GUVSORT_TYPE_NAME_MEASUREMENT_STATUS "guvsort.MeasurementStatus.v2"
#define GUVSORT_TYPE_NAME_GATE_TRIGGER "guvsort.GateTrigger.v2"

/* Service names (iceoryx2) / key expressions (zenoh): printf patterns taking
 * (prefix, instrument). Prefix and instrument: ASCII letters, digits, '-', '_', '.'
 * (the prefix may contain '/' between non-empty segments). */
#define GUVSORT_DEFAULT_PREFIX "guvsort"
#define GUVSORT_SERVICE_EVENTS_FMT "%s/%s/events"
#define GUVSORT_SERVICE_MEASUREMENTS_FMT "%s/%s/measurements"
#define GUVSORT_SERVICE_DECISIONS_FMT "%s/%s/decisions"
#define GUVSORT_SERVICE_POPULATION_FMT "%s/%s/population"
#define GUVSORT_SERVICE_MEASUREMENT_STATUS_FMT "%s/%s/measurement_status"
#define GUVSORT_SERVICE_TRIGGERS_FMT "%s/%s/triggers"

/* iceoryx2 publish-subscribe settings per service (guvsort_proto::SERVICES; printed by
 * `guvsort proto --layout`). A port that opens a service with other settings than its
 * creator is refused (IncompatibleQos): request exactly these (history_size,
 * subscriber_max_buffer_size, enable_safe_overflow, max_subscribers, max_publishers,
 * max_nodes; subscriber buffer_size = BUFFER). */
#define GUVSORT_IOX_EVENTS_HISTORY 0
#define GUVSORT_IOX_EVENTS_BUFFER 128
#define GUVSORT_IOX_EVENTS_SAFE_OVERFLOW 1
#define GUVSORT_IOX_EVENTS_MAX_SUBSCRIBERS 4
#define GUVSORT_IOX_EVENTS_MAX_PUBLISHERS 4
#define GUVSORT_IOX_EVENTS_MAX_NODES 20
#define GUVSORT_IOX_MEASUREMENTS_HISTORY 1
#define GUVSORT_IOX_MEASUREMENTS_BUFFER 4
#define GUVSORT_IOX_MEASUREMENTS_SAFE_OVERFLOW 1
#define GUVSORT_IOX_MEASUREMENTS_MAX_SUBSCRIBERS 8
#define GUVSORT_IOX_MEASUREMENTS_MAX_PUBLISHERS 4
#define GUVSORT_IOX_MEASUREMENTS_MAX_NODES 20
#define GUVSORT_IOX_MEASUREMENT_STATUS_HISTORY 4
#define GUVSORT_IOX_MEASUREMENT_STATUS_BUFFER 8
#define GUVSORT_IOX_MEASUREMENT_STATUS_SAFE_OVERFLOW 1
#define GUVSORT_IOX_MEASUREMENT_STATUS_MAX_SUBSCRIBERS 8
#define GUVSORT_IOX_MEASUREMENT_STATUS_MAX_PUBLISHERS 2
#define GUVSORT_IOX_MEASUREMENT_STATUS_MAX_NODES 20
#define GUVSORT_IOX_DECISIONS_HISTORY 0
#define GUVSORT_IOX_DECISIONS_BUFFER 1024
#define GUVSORT_IOX_DECISIONS_SAFE_OVERFLOW 0
#define GUVSORT_IOX_DECISIONS_MAX_SUBSCRIBERS 8
#define GUVSORT_IOX_DECISIONS_MAX_PUBLISHERS 2
#define GUVSORT_IOX_DECISIONS_MAX_NODES 20
#define GUVSORT_IOX_POPULATION_HISTORY 1
#define GUVSORT_IOX_POPULATION_BUFFER 8
#define GUVSORT_IOX_POPULATION_SAFE_OVERFLOW 1
#define GUVSORT_IOX_POPULATION_MAX_SUBSCRIBERS 8
#define GUVSORT_IOX_POPULATION_MAX_PUBLISHERS 2
#define GUVSORT_IOX_POPULATION_MAX_NODES 20
#define GUVSORT_IOX_TRIGGERS_HISTORY 0
#define GUVSORT_IOX_TRIGGERS_BUFFER 1024
#define GUVSORT_IOX_TRIGGERS_SAFE_OVERFLOW 0
#define GUVSORT_IOX_TRIGGERS_MAX_SUBSCRIBERS 8
#define GUVSORT_IOX_TRIGGERS_MAX_PUBLISHERS 2
#define GUVSORT_IOX_TRIGGERS_MAX_NODES 20

/* The iceoryx2 *event* service named like the events service (GUVSORT_SERVICE_EVENTS_FMT):
 * an acquisition opens it with these settings and notifies after every event or
 * measurement it sends; a sorter with wait = "event" sleeps until notified. */
#define GUVSORT_IOX_EVENTS_NOTIFY_MAX_NOTIFIERS 16
#define GUVSORT_IOX_EVENTS_NOTIFY_MAX_LISTENERS 16
#define GUVSORT_IOX_EVENTS_NOTIFY_MAX_NODES 36
#define GUVSORT_IOX_EVENTS_NOTIFY_EVENT_ID_MAX_VALUE 255
#define GUVSORT_IOX_EVENTS_NOTIFY_NOTIFY_EVENT_ID 0

/* ---- Codes ---------------------------------------------------------------------- */

/* SortDecision.reason (uint16_t); indexes PopulationReport.decisions. */
enum guvsort_reason_code {
    GUVSORT_REASON_SORT = 0,
    GUVSORT_REASON_NOT_TARGET = 1,
    GUVSORT_REASON_LOW_CONFIDENCE = 2,
    GUVSORT_REASON_WARMUP = 3,
    GUVSORT_REASON_REJECT_POROSITY = 4,
    GUVSORT_REASON_REJECT_AREA = 5,
    GUVSORT_REASON_REJECT_DEFORM = 6,
    GUVSORT_REASON_REJECT_CONTOUR = 7,
    GUVSORT_REASON_OUTSIDE_LAW_RANGE = 8,
    GUVSORT_REASON_STIFF_CENSORED = 9,
    GUVSORT_REASON_UNKNOWN_MEASUREMENT = 10,
    GUVSORT_REASON_DEADLINE = 11,
    GUVSORT_REASON_REJECT_TOO_MANY_POINTS = 12,
    GUVSORT_REASON_REJECT_VERSION = 13,
    GUVSORT_REASON_DUPLICATE_INDEX = 14
};
#define GUVSORT_REASON_COUNT 15

/* Index into PopulationReport.drops. */
enum guvsort_drop_reason {
    GUVSORT_DROP_QUEUE_FULL = 0,
    GUVSORT_DROP_TRANSPORT_ERROR = 1,
    GUVSORT_DROP_SHUTDOWN = 2,
    GUVSORT_DROP_SEQUENCE_GAP = 3,
    GUVSORT_DROP_MALFORMED = 4,
    GUVSORT_DROP_RECEIVER_FULL = 5
};
#define GUVSORT_DROP_REASON_COUNT 6

/* SortDecision.verdict (uint8_t). */
enum guvsort_verdict {
    GUVSORT_VERDICT_NO_SORT = 0,
    GUVSORT_VERDICT_SORT = 1,
    GUVSORT_VERDICT_REJECT = 2
};
#define GUVSORT_VERDICT_COUNT 3

/* MeasurementInfo.medium (uint8_t). */
enum guvsort_medium_code {
    GUVSORT_MEDIUM_UNKNOWN = 0,
    GUVSORT_MEDIUM_CELL_CARRIER = 1,   /* 0.49 % methyl cellulose */
    GUVSORT_MEDIUM_CELL_CARRIER_B = 2, /* 0.59 % methyl cellulose */
    GUVSORT_MEDIUM_MC083 = 3,          /* 0.83 % methyl cellulose */
    GUVSORT_MEDIUM_WATER = 4
};
#define GUVSORT_MEDIUM_COUNT 5

/* MeasurementStatus.state (uint8_t). */
enum guvsort_measurement_state {
    GUVSORT_MEASUREMENT_ACCEPTED = 0,
    GUVSORT_MEASUREMENT_REJECTED = 1
};
#define GUVSORT_MEASUREMENT_STATE_COUNT 2

/* MeasurementStatus.field (uint8_t): the MeasurementInfo field a rejection is about. */
enum guvsort_measurement_field {
    GUVSORT_FIELD_NONE = 0,
    GUVSORT_FIELD_VERSION = 1,
    GUVSORT_FIELD_PIXEL_SIZE_UM = 2,
    GUVSORT_FIELD_FLOW_RATE_UL_S = 3,
    GUVSORT_FIELD_CHANNEL_WIDTH_UM = 4,
    GUVSORT_FIELD_MEDIUM = 5,
    GUVSORT_FIELD_TEMPERATURE_C = 6,
    GUVSORT_FIELD_VISCOSITY_MPA_S = 7
};
#define GUVSORT_MEASUREMENT_FIELD_COUNT 8

/* SortDecision.flags: a number is meaningful only if its bit is set (else 0.0); bits 8+
 * are what the K law said. */
#define GUVSORT_DECISION_HAS_LN_K (1u << 0)
#define GUVSORT_DECISION_HAS_DEFORM (1u << 1)
#define GUVSORT_DECISION_HAS_AREA (1u << 2)
#define GUVSORT_DECISION_HAS_POSTERIOR (1u << 3)
#define GUVSORT_DECISION_LAW_OUTSIDE_RANGE (1u << 8)
#define GUVSORT_DECISION_LAW_STIFF_CENSORED (1u << 9)

/* ClassStats.flags. */
#define GUVSORT_CLASS_VALID (1u << 0)
#define GUVSORT_CLASS_CI_LO_UNBOUNDED (1u << 1)
#define GUVSORT_CLASS_CI_HI_UNBOUNDED (1u << 2)
#define GUVSORT_CLASS_NO_DIRECT_MEDIAN (1u << 3)
#define GUVSORT_CLASS_NO_K_RUNNING (1u << 4)

/* ContourEvent.flags: no bits are defined; send 0. */

/* MeasurementStatus.overridden / .defaulted, PopulationReport.measurement_*: fields. */
#define GUVSORT_MFIELD_PIXEL_SIZE_UM (1u << 0)
#define GUVSORT_MFIELD_FLOW_RATE_UL_S (1u << 1)
#define GUVSORT_MFIELD_CHANNEL_WIDTH_UM (1u << 2)
#define GUVSORT_MFIELD_MEDIUM (1u << 3)
#define GUVSORT_MFIELD_TEMPERATURE_C (1u << 4)
#define GUVSORT_MFIELD_VISCOSITY_MPA_S (1u << 5)

/* MeasurementStatus.flags. */
#define GUVSORT_STATUS_HAS_TEMPERATURE (1u << 0)
#define GUVSORT_STATUS_VISCOSITY_FROM_MEDIUM (1u << 1)
#define GUVSORT_STATUS_VISCOSITY_EXTRAPOLATED (1u << 2)

/* ---- Types ---------------------------------------------------------------------- */

/* One contour point, pixel coordinates in the ROI. */
typedef struct guvsort_PointU16 {
    uint16_t x; /* px */
    uint16_t y; /* px */
} guvsort_PointU16;

/* Once per measurement and on change; acquisition -> sorter. */
typedef struct guvsort_MeasurementInfo {
    uint16_t version;          /* GUVSORT_PROTO_VERSION */
    uint8_t medium;            /* enum guvsort_medium_code */
    uint8_t _pad0;
    uint32_t measurement_id;
    double pixel_size_um;      /* um/px */
    double flow_rate_ul_s;     /* uL/s, total */
    double channel_width_um;   /* um */
    double temperature_c;      /* degC, NaN = unknown */
    double viscosity_mpa_s;    /* mPa*s, NaN = compute from medium */
    uint16_t roi_width;        /* px */
    uint16_t roi_height;       /* px */
    uint32_t _pad1;
    uint8_t instrument_id[GUVSORT_INSTRUMENT_ID_LEN]; /* ASCII, NUL-padded */
} guvsort_MeasurementInfo;

/* One traced vesicle contour; acquisition -> sorter. */
typedef struct guvsort_ContourEvent {
    uint16_t version;          /* GUVSORT_PROTO_VERSION */
    uint16_t flags;            /* reserved, zero */
    uint32_t measurement_id;
    uint64_t event_index;      /* contiguous per measurement, from 0 */
    uint64_t timestamp_ns;     /* acquisition clock */
    uint64_t frame;
    uint32_t n_points;         /* <= GUVSORT_MAX_POINTS */
    uint32_t _pad0;
    guvsort_PointU16 points[GUVSORT_MAX_POINTS];
} guvsort_ContourEvent;

/* The sorter's answer for one event; sorter -> gate. */
typedef struct guvsort_SortDecision {
    uint16_t version;          /* GUVSORT_PROTO_VERSION */
    uint8_t verdict;           /* enum guvsort_verdict */
    int8_t class_;             /* population class, -1 none ("class" in Rust) */
    uint32_t measurement_id;
    uint64_t event_index;
    uint16_t reason;           /* enum guvsort_reason_code */
    uint16_t _pad0;
    uint32_t flags;            /* GUVSORT_DECISION_* */
    float posterior;
    float deform_corrected;
    double ln_k;               /* ln(N/m) */
    float area_um;             /* um^2 */
    uint32_t _pad1;
    uint64_t recv_ns;          /* sorter CLOCK_MONOTONIC */
    uint64_t send_ns;          /* sorter CLOCK_MONOTONIC */
    uint64_t acq_timestamp_ns; /* ContourEvent.timestamp_ns, echoed */
} guvsort_SortDecision;

/* One population class inside a PopulationReport. */
typedef struct guvsort_ClassStats {
    uint32_t flags;            /* GUVSORT_CLASS_* */
    uint32_t _pad0;
    uint64_t n;
    double weight;
    double lnk_mean;           /* ln(N/m) */
    double lnk_sd;             /* ln(N/m) */
    double k_running;          /* N/m */
    double k_ci_lo;            /* N/m */
    double k_ci_hi;            /* N/m */
    double k_direct_median;    /* N/m */
} guvsort_ClassStats;

/* An adopted mixture-model change (PopulationReport.last_change). */
typedef struct guvsort_ModelChange {
    uint64_t at_event;         /* events_in when adopted; 0 = no change yet */
    uint32_t snapshot_events;  /* events of the refit's snapshot */
    uint8_t old_n;             /* components of the old model */
    uint8_t new_n;             /* components of the new model */
    uint8_t _pad[2];
    double ll_gain_nats;       /* log-likelihood gain on the snapshot, total nats */
    double old_mean[GUVSORT_MAX_CLASSES];   /* ln(N/m), by class label */
    double old_weight[GUVSORT_MAX_CLASSES];
    double new_mean[GUVSORT_MAX_CLASSES];   /* ln(N/m), by class label */
    double new_weight[GUVSORT_MAX_CLASSES];
} guvsort_ModelChange;

/* Running population state and counters; sorter -> monitor. */
typedef struct guvsort_PopulationReport {
    uint16_t version;          /* GUVSORT_PROTO_VERSION */
    uint8_t n_classes;         /* <= GUVSORT_MAX_CLASSES */
    uint8_t _pad0;
    uint32_t measurement_id;
    uint64_t report_index;
    uint64_t time_ns;          /* sorter CLOCK_MONOTONIC */
    uint64_t events_in;
    uint64_t decisions[GUVSORT_MAX_REASONS];  /* per reason code */
    uint64_t drops[GUVSORT_MAX_DROP_REASONS]; /* per drop reason */
    guvsort_ClassStats classes[GUVSORT_MAX_CLASSES];
    uint64_t model_changes;    /* mixture-model changes adopted so far */
    guvsort_ModelChange last_change;
    uint32_t measurement_overridden; /* GUVSORT_MFIELD_*: replaced by measurement.overrides */
    uint32_t measurement_defaulted;  /* GUVSORT_MFIELD_*: filled in by measurement.defaults */
} guvsort_PopulationReport;

/* The sorter's answer to each MeasurementInfo; sorter -> acquisition. */
typedef struct guvsort_MeasurementStatus {
    uint16_t version;          /* GUVSORT_PROTO_VERSION */
    uint8_t state;             /* enum guvsort_measurement_state */
    uint8_t field;             /* enum guvsort_measurement_field */
    uint32_t measurement_id;
    uint64_t time_ns;          /* sorter CLOCK_MONOTONIC */
    uint32_t overridden;       /* GUVSORT_MFIELD_* */
    uint32_t defaulted;        /* GUVSORT_MFIELD_* */
    double pixel_size_um;      /* effective values; 0.0 when rejected */
    double flow_rate_ul_s;
    double channel_width_um;
    double temperature_c;      /* GUVSORT_STATUS_HAS_TEMPERATURE, else 0.0 */
    double viscosity_mpa_s;
    uint32_t flags;            /* GUVSORT_STATUS_* */
    uint32_t _pad0;
    uint8_t message[GUVSORT_STATUS_MESSAGE_LEN]; /* UTF-8, NUL-padded */
} guvsort_MeasurementStatus;

/* One fired sort pulse; gate -> DAQ / FPGA (GUVSORT_SERVICE_TRIGGERS_FMT). */
typedef struct guvsort_GateTrigger {
    uint16_t version;          /* GUVSORT_PROTO_VERSION */
    uint8_t mode;              /* coincidence mode: 0 purity, 1 yield, 2 single */
    int8_t class_;             /* class of the sorted event (SortDecision.class) */
    uint32_t measurement_id;
    uint64_t event_index;
    uint64_t acq_timestamp_ns; /* SortDecision.acq_timestamp_ns */
    uint64_t target_ns;        /* due: acquisition + transit delay - lead, CLOCK_MONOTONIC */
    uint64_t fired_ns;         /* when the gate fired it, its CLOCK_MONOTONIC */
    uint32_t pulse_ns;         /* pulse width */
    uint32_t _pad0;
} guvsort_GateTrigger;

/* ---- Layout pins (same numbers as guvsort_proto::layouts()) ------------------------ */

#define GUVSORT_CHECK_SIZE(T, s, a)                                                      \
    GUVSORT_STATIC_ASSERT(sizeof(T) == (s), #T " size");                                 \
    GUVSORT_STATIC_ASSERT(_Alignof(T) == (a), #T " alignment")
#define GUVSORT_CHECK_OFF(T, f, o) GUVSORT_STATIC_ASSERT(offsetof(T, f) == (o), #T "." #f)

#ifdef __cplusplus
#undef GUVSORT_CHECK_SIZE
#define GUVSORT_CHECK_SIZE(T, s, a)                                                      \
    GUVSORT_STATIC_ASSERT(sizeof(T) == (s), #T " size");                                 \
    GUVSORT_STATIC_ASSERT(alignof(T) == (a), #T " alignment")
#endif

GUVSORT_CHECK_SIZE(guvsort_PointU16, 4, 2);
GUVSORT_CHECK_OFF(guvsort_PointU16, y, 2);

GUVSORT_CHECK_SIZE(guvsort_MeasurementInfo, 88, 8);
GUVSORT_CHECK_OFF(guvsort_MeasurementInfo, medium, 2);
GUVSORT_CHECK_OFF(guvsort_MeasurementInfo, measurement_id, 4);
GUVSORT_CHECK_OFF(guvsort_MeasurementInfo, pixel_size_um, 8);
GUVSORT_CHECK_OFF(guvsort_MeasurementInfo, viscosity_mpa_s, 40);
GUVSORT_CHECK_OFF(guvsort_MeasurementInfo, roi_width, 48);
GUVSORT_CHECK_OFF(guvsort_MeasurementInfo, _pad1, 52);
GUVSORT_CHECK_OFF(guvsort_MeasurementInfo, instrument_id, 56);

GUVSORT_CHECK_SIZE(guvsort_ContourEvent, 16424, 8);
GUVSORT_CHECK_OFF(guvsort_ContourEvent, measurement_id, 4);
GUVSORT_CHECK_OFF(guvsort_ContourEvent, event_index, 8);
GUVSORT_CHECK_OFF(guvsort_ContourEvent, timestamp_ns, 16);
GUVSORT_CHECK_OFF(guvsort_ContourEvent, frame, 24);
GUVSORT_CHECK_OFF(guvsort_ContourEvent, n_points, 32);
GUVSORT_CHECK_OFF(guvsort_ContourEvent, points, 40);

GUVSORT_CHECK_SIZE(guvsort_SortDecision, 72, 8);
GUVSORT_CHECK_OFF(guvsort_SortDecision, class_, 3);
GUVSORT_CHECK_OFF(guvsort_SortDecision, event_index, 8);
GUVSORT_CHECK_OFF(guvsort_SortDecision, reason, 16);
GUVSORT_CHECK_OFF(guvsort_SortDecision, flags, 20);
GUVSORT_CHECK_OFF(guvsort_SortDecision, posterior, 24);
GUVSORT_CHECK_OFF(guvsort_SortDecision, ln_k, 32);
GUVSORT_CHECK_OFF(guvsort_SortDecision, area_um, 40);
GUVSORT_CHECK_OFF(guvsort_SortDecision, recv_ns, 48);
GUVSORT_CHECK_OFF(guvsort_SortDecision, acq_timestamp_ns, 64);

GUVSORT_CHECK_SIZE(guvsort_ClassStats, 72, 8);
GUVSORT_CHECK_OFF(guvsort_ClassStats, n, 8);
GUVSORT_CHECK_OFF(guvsort_ClassStats, k_direct_median, 64);

GUVSORT_CHECK_SIZE(guvsort_ModelChange, 280, 8);
GUVSORT_CHECK_OFF(guvsort_ModelChange, ll_gain_nats, 16);
GUVSORT_CHECK_OFF(guvsort_ModelChange, new_weight, 216);

GUVSORT_CHECK_SIZE(guvsort_MeasurementStatus, 256, 8);
GUVSORT_CHECK_OFF(guvsort_MeasurementStatus, time_ns, 8);
GUVSORT_CHECK_OFF(guvsort_MeasurementStatus, viscosity_mpa_s, 56);
GUVSORT_CHECK_OFF(guvsort_MeasurementStatus, message, 72);

GUVSORT_CHECK_SIZE(guvsort_GateTrigger, 48, 8);
GUVSORT_CHECK_OFF(guvsort_GateTrigger, class_, 3);
GUVSORT_CHECK_OFF(guvsort_GateTrigger, event_index, 8);
GUVSORT_CHECK_OFF(guvsort_GateTrigger, target_ns, 24);
GUVSORT_CHECK_OFF(guvsort_GateTrigger, pulse_ns, 40);

GUVSORT_CHECK_SIZE(guvsort_PopulationReport, 1224, 8);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, model_changes, 928);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, last_change, 936);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, measurement_defaulted, 1220);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, n_classes, 2);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, measurement_id, 4);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, events_in, 24);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, decisions, 32);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, drops, 288);
GUVSORT_CHECK_OFF(guvsort_PopulationReport, classes, 352);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* GUVSORT_PROTO_H */
