//! Wire types of guvsort: the exact bytes that travel between acquisition, the sorter,
//! a sort gate and a monitor.
//!
//! Four message types cross process (and language) boundaries:
//!
//! | type | direction | when | iceoryx2 type name | size |
//! |---|---|---|---|---|
//! | [`MeasurementInfo`] | acquisition → sorter | once per measurement and on change | `guvsort.MeasurementInfo.v2` | 88 |
//! | [`ContourEvent`] | acquisition → sorter | per vesicle | `guvsort.ContourEvent.v2` | 16 424 |
//! | [`SortDecision`] | sorter → gate, recorder | exactly one per event | `guvsort.SortDecision.v2` | 72 |
//! | [`PopulationReport`] | sorter → monitor | every few hundred ms | `guvsort.PopulationReport.v2` | 928 |
//!
//! Nested element types: [`PointU16`] (`guvsort.PointU16.v2`, 4 bytes) and [`ClassStats`]
//! (`guvsort.ClassStats.v2`, 72 bytes).
//!
//! All are `#[repr(C)]`, `Copy`, fixed size, little-endian on every platform we run on
//! (x86-64, aarch64), with every padding byte an explicit, named `_pad*` field (always
//! written as zero). [`layouts()`] lists every field with offset, size, type and unit,
//! computed from the definitions with [`core::mem::offset_of!`]; the tables below are the
//! same information for readers.
//!
//! # Why fixed-size, repr(C)
//!
//! iceoryx2 shares the payload's memory between processes; zenoh carries the same bytes
//! ([`Wire::as_bytes`] / [`Wire::from_bytes`]). A Python `ctypes.Structure` with the same
//! field list (and a `type_name()` class method returning [`Wire::TYPE_NAME`]) can talk to
//! guvsort on either transport. iceoryx2 matches payloads only by type-name string, size
//! and alignment, **not** by fields, so every type name carries a version (`.v1`) and every
//! payload starts with a `version: u16` field that receivers check ([`Wire::validate`]).
//! Any layout change bumps both [`PROTO_VERSION`] and the `.vN` suffix.
//!
//! **Invariant:** all bit patterns are valid values of these types — fields are integers,
//! floats and arrays of them; enums ([`ReasonCode`], [`Verdict`], [`DropReason`],
//! [`MediumCode`]) travel as plain integers and are decoded with `from_*` functions that
//! return `None` for unknown codes. Hence decoding bytes can never produce UB, only a
//! value that [`Wire::validate`] rejects.
//!
//! **Invariant:** no NaN in [`SortDecision`] or [`PopulationReport`]. A quantity that was
//! not computed (ln K of a rejected event, an unbounded confidence limit) is written as
//! `0.0` and a flag bit says it is absent ([`decision_flags`], [`class_flags`]). NaN
//! appears only in [`MeasurementInfo`], where the acquisition side uses it for
//! "unknown" (`temperature_c`, `viscosity_mpa_s`).
//!
//! # Points: u16, not i16
//!
//! Contour points are pixel coordinates inside the region of interest, `0 ≤ x < roi_width`,
//! `0 ≤ y < roi_height`; they are never negative and ROIs are far below 65 536 pixels, so
//! `u16` (as in dclab's uint16 contours) loses nothing and halves the payload against i32.
//! A file contour stored as int32 is converted (and checked) by the reader, not here.
//!
//! # Variable-length contours
//!
//! [`ContourEvent`] always carries [`MAX_POINTS`] slots (~16 KiB) and uses the first
//! `n_points`. iceoryx2 also supports slice payloads (`[PointU16]` with the event fields
//! in a user header), which would shrink a typical 200-point event to ~0.8 KiB; the fixed
//! form is what guvsort speaks today because it is one type for both transports and for
//! Python's ctypes. A slice service would get its own type name
//! (`guvsort.PointU16.v2` elements, header `guvsort.ContourHeader.v2`).
//!
//! # Contracts, fields, bits and services: one definition
//!
//! Everything a peer must know beyond the byte layout is defined once, here, as data,
//! and `guvsort proto --layout [--json]` prints it (the Markdown form is the `## Layout`
//! section of `proto/README.md`, kept equal by a test):
//!
//! * every field's unit and meaning, the enum or flag set it holds, and what an array
//!   index means ([`layouts()`]);
//! * every enum value with its meaning (`ALL` / [`ReasonCode::meaning`] …) and every flag
//!   bit with its meaning ([`DECISION_FLAGS`], [`CLASS_FLAGS`], [`CONTOUR_EVENT_FLAGS`],
//!   [`MEASUREMENT_FIELDS`]);
//! * the contour, clock, index and measurement contracts ([`CONTRACTS`]);
//! * every iceoryx2 service a client opens or notifies, with every setting it must
//!   request, and every zenoh key expression with reliability, congestion control and
//!   priority ([`SERVICES`]).
//!
//! The C header (`proto/include/guvsort_proto.h`) and the Python mirror
//! (`clients/python`) are compared with this definition by tests, both ways.
#![forbid(unsafe_op_in_unsafe_fn)]

use core::mem::{align_of, offset_of, size_of};
use serde::{Deserialize, Serialize};

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

#[cfg(feature = "layout")]
pub mod layout;

/// Version of the wire layout; the first field of every message.
pub const PROTO_VERSION: u16 = 2;
/// Capacity of [`ContourEvent::points`].
pub const MAX_POINTS: usize = 4096;
/// Capacity of [`PopulationReport::classes`].
pub const MAX_CLASSES: usize = 8;
/// Slots of [`PopulationReport::decisions`]; room for reason codes not yet defined.
pub const MAX_REASONS: usize = 32;
/// Slots of [`PopulationReport::drops`].
pub const MAX_DROP_REASONS: usize = 8;
/// Length of [`MeasurementInfo::instrument_id`].
pub const INSTRUMENT_ID_LEN: usize = 32;

// ---------------------------------------------------------------------------------------
// Codes
// ---------------------------------------------------------------------------------------

macro_rules! code_enum {
    (
        $(#[$meta:meta])*
        $name:ident : $repr:ty { $( $(#[doc = $vdoc:literal])* $var:ident = $val:expr ),+ $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[repr($repr)]
        pub enum $name { $( $(#[doc = $vdoc])* $var = $val ),+ }

        impl $name {
            /// Every code, in numeric order.
            pub const ALL: &'static [$name] = &[$($name::$var),+];
            /// Number of defined codes.
            pub const COUNT: usize = Self::ALL.len();

            /// The code for a wire value; `None` for a value this version does not know.
            pub const fn from_repr(v: $repr) -> Option<Self> {
                match v { $( x if x == $val => Some($name::$var), )+ _ => None }
            }

            /// The wire value.
            pub const fn code(self) -> $repr { self as $repr }

            /// The stable upper-case name, e.g. `"SORT"`.
            pub const fn name(self) -> &'static str {
                match self { $( $name::$var => stringify!($var), )+ }
            }

            /// What the code means (its doc comment): for the layout JSON and the mirrors.
            pub fn meaning(self) -> &'static str {
                match self { $( $name::$var => concat!($($vdoc),*).trim(), )+ }
            }

            /// The code with this [`name`](Self::name); `None` if there is none.
            pub fn from_name(s: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|c| c.name() == s)
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

code_enum! {
    /// Why a [`SortDecision`] was made. Travels as `u16`; numbering is stable (never
    /// reused, only appended, each code < [`MAX_REASONS`]) and indexes
    /// [`PopulationReport::decisions`].
    #[allow(non_camel_case_types)]
    ReasonCode: u16 {
        /// Target population, confident: sorted (verdict 1).
        SORT = 0,
        /// Confidently assigned to a non-target population (verdict 0).
        NOT_TARGET = 1,
        /// Posterior of the best class below policy.min_posterior (verdict 0).
        LOW_CONFIDENCE = 2,
        /// Mixture not yet warmed up; no class yet (verdict 0, class -1).
        WARMUP = 3,
        /// Porosity (area ratio) out of the gate: not a clean vesicle (verdict 2).
        REJECT_POROSITY = 4,
        /// Area out of the gate (verdict 2).
        REJECT_AREA = 5,
        /// Deformation out of the gate (verdict 2).
        REJECT_DEFORM = 6,
        /// Contour unusable: fewer than 3 points, collinear, zero area, or a point outside
        /// the ROI declared in MeasurementInfo (verdict 2).
        REJECT_CONTOUR = 7,
        /// Outside the validity range of the K law (verdict per policy.outside_law_range).
        OUTSIDE_LAW_RANGE = 8,
        /// Too stiff to resolve: K is only a lower bound (verdict per policy.censored).
        STIFF_CENSORED = 9,
        /// The event's measurement_id has no accepted MeasurementInfo (never announced, or
        /// rejected: see MeasurementStatus) (verdict 2).
        UNKNOWN_MEASUREMENT = 10,
        /// The event was older than policy.deadline_us when decided: the fail-safe verdict
        /// (policy.fail_safe) instead of the class's.
        DEADLINE = 11,
        /// n_points > MAX_POINTS (verdict 2).
        REJECT_TOO_MANY_POINTS = 12,
        /// The payload's version is not PROTO_VERSION (verdict 2).
        REJECT_VERSION = 13,
        /// An event with this or a higher event_index of the same measurement was already
        /// decided (verdict 2).
        DUPLICATE_INDEX = 14,
    }
}

impl ReasonCode {
    /// The code for a `u16` from the wire; `None` for an unknown value.
    pub const fn from_u16(v: u16) -> Option<Self> {
        Self::from_repr(v)
    }
}

code_enum! {
    /// Why an incoming message or an outgoing decision was lost. Travels as an index
    /// into [`PopulationReport::drops`]; stable numbering, each code < [`MAX_DROP_REASONS`].
    #[allow(non_camel_case_types)]
    DropReason: u8 {
        /// A bounded queue between transport and hot loop was full (zenoh input).
        QUEUE_FULL = 0,
        /// The transport failed to deliver or receive.
        TRANSPORT_ERROR = 1,
        /// Arrived but not taken when serve stopped.
        SHUTDOWN = 2,
        /// A gap in event_index within one measurement: events lost before they reached
        /// the sorter (or never sent: indices must go up by exactly 1).
        SEQUENCE_GAP = 3,
        /// A payload of the wrong length (zenoh).
        MALFORMED = 4,
        /// A slow receiver's buffer was full; its copy of a decision was discarded (not an
        /// event drop: counted apart, not in events_in = decisions + drops).
        RECEIVER_FULL = 5,
    }
}

code_enum! {
    /// [`SortDecision::verdict`].
    Verdict: u8 {
        /// Let the vesicle pass.
        NoSort = 0,
        /// Deflect the vesicle.
        Sort = 1,
        /// Not a valid vesicle event (bad contour, gate, unknown measurement, version).
        Reject = 2,
    }
}

code_enum! {
    /// [`MeasurementInfo::medium`]. The dclab `setup:medium` string of each is in
    /// [`MediumCode::dclab_name`].
    MediumCode: u8 {
        /// Not known; the viscosity must then be given (viscosity_mpa_s).
        Unknown = 0,
        /// CellCarrier, 0.49 % methyl cellulose in PBS (dclab "CellCarrier").
        CellCarrier = 1,
        /// CellCarrierB, 0.59 % methyl cellulose in PBS (dclab "CellCarrierB").
        CellCarrierB = 2,
        /// 0.83 % methyl cellulose in PBS (dclab "0.83%").
        Mc083 = 3,
        /// Water (dclab "water").
        Water = 4,
    }
}

impl MediumCode {
    /// The `setup:medium` string dclab and Shape-In use for the medium (`None` for
    /// [`MediumCode::Unknown`]).
    pub const fn dclab_name(self) -> Option<&'static str> {
        match self {
            MediumCode::Unknown => None,
            MediumCode::CellCarrier => Some("CellCarrier"),
            MediumCode::CellCarrierB => Some("CellCarrierB"),
            MediumCode::Mc083 => Some("0.83%"),
            MediumCode::Water => Some("water"),
        }
    }
}

const _: () = assert!(ReasonCode::COUNT <= MAX_REASONS);
const _: () = assert!(DropReason::COUNT <= MAX_DROP_REASONS);

/// One bit of a flags field, with its meaning (an entry of [`DECISION_FLAGS`],
/// [`CLASS_FLAGS`], [`CONTOUR_EVENT_FLAGS`], [`MEASUREMENT_FIELDS`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FlagBit {
    /// The constant's name, e.g. `"HAS_LN_K"`.
    pub name: &'static str,
    /// The bit's value (a power of two).
    pub value: u64,
    doc: &'static str,
}

impl FlagBit {
    /// What the bit means when set.
    pub fn meaning(&self) -> &'static str {
        self.doc.trim()
    }
}

macro_rules! flag_set {
    (
        $(#[$meta:meta])*
        $module:ident, $table:ident : $ty:ty { $( $(#[doc = $fdoc:literal])* $name:ident = $val:expr ),* $(,)? }
    ) => {
        $(#[$meta])*
        pub mod $module {
            $( $(#[doc = $fdoc])* pub const $name: $ty = $val; )*
        }

        #[doc = concat!("Every bit of [`", stringify!($module), "`], with its meaning, in bit order.")]
        pub const $table: &[FlagBit] = &[ $( FlagBit { name: stringify!($name), value: $module::$name as u64, doc: concat!($($fdoc),*) } ),* ];
    };
}

flag_set! {
    /// Bits of [`SortDecision::flags`]: a number is meaningful only if its bit is set;
    /// otherwise it is `0.0` on the wire. Bits 8 and up carry what the K law said.
    decision_flags, DECISION_FLAGS: u32 {
        /// ln_k holds a value.
        HAS_LN_K = 1 << 0,
        /// deform_corrected holds a value.
        HAS_DEFORM = 1 << 1,
        /// area_um holds a value.
        HAS_AREA = 1 << 2,
        /// posterior (and class) hold a value.
        HAS_POSTERIOR = 1 << 3,
        /// D or the reduced area lie outside the direct law's validity range; ln_k is an
        /// extrapolation.
        LAW_OUTSIDE_RANGE = 1 << 8,
        /// D below the resolution floor: ln_k is a lower bound (the vesicle is stiffer).
        LAW_STIFF_CENSORED = 1 << 9,
    }
}

flag_set! {
    /// Bits of [`ClassStats::flags`]. A number whose "absent" bit is set is written as 0.0.
    class_flags, CLASS_FLAGS: u32 {
        /// The class entry is filled in.
        VALID = 1 << 0,
        /// k_ci_lo is unbounded (written as 0.0).
        CI_LO_UNBOUNDED = 1 << 1,
        /// k_ci_hi is unbounded (written as 0.0).
        CI_HI_UNBOUNDED = 1 << 2,
        /// No direct-law median yet (k_direct_median written as 0.0).
        NO_DIRECT_MEDIAN = 1 << 3,
        /// No running K yet: too few events, or a non-positive D(A) slope (k_running
        /// written as 0.0; both CI bits are set too).
        NO_K_RUNNING = 1 << 4,
    }
}

code_enum! {
    /// [`MeasurementStatus::state`].
    #[allow(non_camel_case_types)]
    MeasurementState: u8 {
        /// The measurement was taken: its events are decided with the effective values in
        /// the status.
        ACCEPTED = 0,
        /// The measurement was refused (field and message say why): its events get
        /// UNKNOWN_MEASUREMENT until an acceptable MeasurementInfo with its id arrives.
        REJECTED = 1,
    }
}

code_enum! {
    /// [`MeasurementStatus::field`]: the MeasurementInfo field a rejection is about.
    #[allow(non_camel_case_types)]
    MeasurementField: u8 {
        /// No field (accepted).
        NONE = 0,
        /// version is not PROTO_VERSION.
        VERSION = 1,
        /// pixel_size_um missing or invalid.
        PIXEL_SIZE_UM = 2,
        /// flow_rate_ul_s missing or invalid.
        FLOW_RATE_UL_S = 3,
        /// channel_width_um missing or invalid.
        CHANNEL_WIDTH_UM = 4,
        /// medium unknown while the viscosity must be computed.
        MEDIUM = 5,
        /// temperature_c missing (NaN) while the viscosity must be computed, or invalid.
        TEMPERATURE_C = 6,
        /// viscosity_mpa_s invalid, or the viscosity model failed.
        VISCOSITY_MPA_S = 7,
    }
}

flag_set! {
    /// Bits naming MeasurementInfo fields in [`MeasurementStatus::overridden`] /
    /// [`MeasurementStatus::defaulted`] and the PopulationReport's copies of them.
    measurement_fields, MEASUREMENT_FIELDS: u32 {
        /// pixel_size_um.
        PIXEL_SIZE_UM = 1 << 0,
        /// flow_rate_ul_s.
        FLOW_RATE_UL_S = 1 << 1,
        /// channel_width_um.
        CHANNEL_WIDTH_UM = 1 << 2,
        /// medium.
        MEDIUM = 1 << 3,
        /// temperature_c.
        TEMPERATURE_C = 1 << 4,
        /// viscosity_mpa_s.
        VISCOSITY_MPA_S = 1 << 5,
    }
}

flag_set! {
    /// Bits of [`MeasurementStatus::flags`].
    status_flags, STATUS_FLAGS: u32 {
        /// temperature_c holds a value (else 0.0: unknown and not needed).
        HAS_TEMPERATURE = 1 << 0,
        /// The viscosity was computed from medium and temperature (else it was given).
        VISCOSITY_FROM_MEDIUM = 1 << 1,
        /// The temperature lies outside the viscosity model's calibrated range: the
        /// viscosity is an extrapolation.
        VISCOSITY_EXTRAPOLATED = 1 << 2,
    }
}

flag_set! {
    /// Bits of [`ContourEvent::flags`]: none are defined in this version. Send 0; the
    /// sorter ignores the field.
    contour_event_flags, CONTOUR_EVENT_FLAGS: u16 {}
}

// ---------------------------------------------------------------------------------------
// Types
// ---------------------------------------------------------------------------------------

/// One contour point, pixel coordinates in the ROI.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.PointU16.v2")
)]
#[repr(C)]
pub struct PointU16 {
    /// Column, px.
    pub x: u16,
    /// Row, px.
    pub y: u16,
}

/// What the sorter needs to know about a measurement. Sent once per measurement and
/// again whenever something changes.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.MeasurementInfo.v2")
)]
#[repr(C)]
pub struct MeasurementInfo {
    /// [`PROTO_VERSION`].
    pub version: u16,
    /// [`MediumCode`] as `u8`.
    pub medium: u8,
    /// Zero.
    pub _pad0: u8,
    /// Identifies the measurement.
    pub measurement_id: u32,
    /// µm per pixel.
    pub pixel_size_um: f64,
    /// Total flow rate, µL/s.
    pub flow_rate_ul_s: f64,
    /// Channel width, µm.
    pub channel_width_um: f64,
    /// °C; NaN = unknown.
    pub temperature_c: f64,
    /// mPa·s; NaN = compute from medium and temperature.
    pub viscosity_mpa_s: f64,
    /// ROI width, px.
    pub roi_width: u16,
    /// ROI height, px.
    pub roi_height: u16,
    /// Zero.
    pub _pad1: u32,
    /// Instrument identifier, ASCII, NUL-padded.
    pub instrument_id: [u8; INSTRUMENT_ID_LEN],
}

/// One traced vesicle contour: the hot-path message (16 424 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.ContourEvent.v2")
)]
#[repr(C)]
pub struct ContourEvent {
    /// [`PROTO_VERSION`].
    pub version: u16,
    /// Reserved, zero.
    pub flags: u16,
    /// The measurement this event belongs to.
    pub measurement_id: u32,
    /// Contiguous per measurement, from 0.
    pub event_index: u64,
    /// Acquisition timestamp, ns (acquisition clock).
    pub timestamp_ns: u64,
    /// Camera frame number.
    pub frame: u64,
    /// Used entries of [`points`](Self::points).
    pub n_points: u32,
    /// Zero.
    pub _pad0: u32,
    /// Contour; only the first `n_points` are meaningful (the rest are zero when built
    /// with [`ContourEvent::new`]).
    pub points: [PointU16; MAX_POINTS],
}

/// The sorter's answer for one event.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.SortDecision.v2")
)]
#[repr(C)]
pub struct SortDecision {
    /// [`PROTO_VERSION`].
    pub version: u16,
    /// [`Verdict`] as `u8`.
    pub verdict: u8,
    /// Population class, −1 none.
    pub class: i8,
    /// Echoed from the event.
    pub measurement_id: u32,
    /// Echoed from the event.
    pub event_index: u64,
    /// [`ReasonCode`] as `u16`.
    pub reason: u16,
    /// Zero.
    pub _pad0: u16,
    /// [`decision_flags`].
    pub flags: u32,
    /// Posterior probability of `class`.
    pub posterior: f32,
    /// Deformation after pixelation correction.
    pub deform_corrected: f32,
    /// ln K (direct law), K in N/m.
    pub ln_k: f64,
    /// Area, µm².
    pub area_um: f32,
    /// Zero.
    pub _pad1: u32,
    /// Sorter CLOCK_MONOTONIC at receipt, ns.
    pub recv_ns: u64,
    /// Sorter CLOCK_MONOTONIC just before send, ns.
    pub send_ns: u64,
    /// Acquisition timestamp of the event, echoed.
    pub acq_timestamp_ns: u64,
}

/// Statistics of one population class inside a [`PopulationReport`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.ClassStats.v2")
)]
#[repr(C)]
pub struct ClassStats {
    /// [`class_flags`].
    pub flags: u32,
    /// Zero.
    pub _pad0: u32,
    /// Events assigned to the class.
    pub n: u64,
    /// Mixture weight.
    pub weight: f64,
    /// Mean of ln K.
    pub lnk_mean: f64,
    /// Standard deviation of ln K.
    pub lnk_sd: f64,
    /// Running K, N/m.
    pub k_running: f64,
    /// Lower confidence limit of K, N/m (0.0 with [`class_flags::CI_LO_UNBOUNDED`]).
    pub k_ci_lo: f64,
    /// Upper confidence limit of K, N/m (0.0 with [`class_flags::CI_HI_UNBOUNDED`]).
    pub k_ci_hi: f64,
    /// Median of per-event direct K, N/m (0.0 with [`class_flags::NO_DIRECT_MEDIAN`]).
    pub k_direct_median: f64,
}

impl ClassStats {
    /// The number unless `flag` says it is absent (then the field holds 0.0).
    fn unless(&self, flag: u32, v: f64) -> Option<f64> {
        (self.flags & flag == 0).then_some(v)
    }
    /// Running K, N/m; `None` with [`class_flags::NO_K_RUNNING`].
    pub fn running_k(&self) -> Option<f64> {
        self.unless(class_flags::NO_K_RUNNING, self.k_running)
    }
    /// Lower confidence limit of K, N/m; `None` (unbounded) with
    /// [`class_flags::CI_LO_UNBOUNDED`].
    pub fn ci_lo(&self) -> Option<f64> {
        self.unless(class_flags::CI_LO_UNBOUNDED, self.k_ci_lo)
    }
    /// Upper confidence limit of K, N/m; `None` (unbounded) with
    /// [`class_flags::CI_HI_UNBOUNDED`].
    pub fn ci_hi(&self) -> Option<f64> {
        self.unless(class_flags::CI_HI_UNBOUNDED, self.k_ci_hi)
    }
    /// Median direct K, N/m; `None` with [`class_flags::NO_DIRECT_MEDIAN`].
    pub fn direct_median(&self) -> Option<f64> {
        self.unless(class_flags::NO_DIRECT_MEDIAN, self.k_direct_median)
    }
}

/// Length of [`MeasurementStatus::message`].
pub const STATUS_MESSAGE_LEN: usize = 184;

/// The sorter's answer to a [`MeasurementInfo`]: accepted (with the values it will use)
/// or rejected (with the field and why). One per MeasurementInfo received.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.MeasurementStatus.v2")
)]
#[repr(C)]
pub struct MeasurementStatus {
    /// [`PROTO_VERSION`].
    pub version: u16,
    /// [`MeasurementState`] as `u8`.
    pub state: u8,
    /// [`MeasurementField`] as `u8`: the field a rejection is about.
    pub field: u8,
    /// The measurement answered.
    pub measurement_id: u32,
    /// Sorter CLOCK_MONOTONIC, ns.
    pub time_ns: u64,
    /// [`measurement_fields`] bits: values the scene config's `measurement.overrides`
    /// replaced (whatever the acquisition sent).
    pub overridden: u32,
    /// [`measurement_fields`] bits: values the acquisition left unknown (NaN, medium 0)
    /// that `measurement.defaults` filled in.
    pub defaulted: u32,
    /// Effective pixel size, µm/px (0.0 when rejected).
    pub pixel_size_um: f64,
    /// Effective flow rate, µL/s (0.0 when rejected).
    pub flow_rate_ul_s: f64,
    /// Effective channel width, µm (0.0 when rejected).
    pub channel_width_um: f64,
    /// Effective temperature, °C (0.0 unless [`status_flags::HAS_TEMPERATURE`]).
    pub temperature_c: f64,
    /// Effective viscosity, mPa·s (0.0 when rejected).
    pub viscosity_mpa_s: f64,
    /// [`status_flags`].
    pub flags: u32,
    /// Zero.
    pub _pad0: u32,
    /// UTF-8, NUL-padded: why it was rejected (naming the field and the config key), or
    /// what was overridden or defaulted.
    pub message: [u8; STATUS_MESSAGE_LEN],
}

/// The sorter's announced mixture-model changes (a background refit that was adopted).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.ModelChange.v2")
)]
#[repr(C)]
pub struct ModelChange {
    /// events_in (sorter's count) when the change was adopted; 0 = no change yet.
    pub at_event: u64,
    /// Events of the refit's snapshot (reservoir) the comparison was made on.
    pub snapshot_events: u32,
    /// Components of the old model (≤ [`MAX_CLASSES`]).
    pub old_n: u8,
    /// Components of the new model (≤ [`MAX_CLASSES`]).
    pub new_n: u8,
    /// Zero.
    pub _pad: [u8; 2],
    /// Log-likelihood gain of the new model over the local optimum of the old one on the
    /// snapshot, total nats.
    pub ll_gain_nats: f64,
    /// ln K (ln N/m) means of the old model, by class label; entries ≥ `old_n` are 0.
    pub old_mean: [f64; MAX_CLASSES],
    /// Weights of the old model, by class label; entries ≥ `old_n` are 0.
    pub old_weight: [f64; MAX_CLASSES],
    /// ln K (ln N/m) means of the new model, by class label; entries ≥ `new_n` are 0.
    pub new_mean: [f64; MAX_CLASSES],
    /// Weights of the new model, by class label; entries ≥ `new_n` are 0.
    pub new_weight: [f64; MAX_CLASSES],
}

/// Running state of the populations and the sorter's counters.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.PopulationReport.v2")
)]
#[repr(C)]
pub struct PopulationReport {
    /// [`PROTO_VERSION`].
    pub version: u16,
    /// Valid entries of [`classes`](Self::classes).
    pub n_classes: u8,
    /// Zero.
    pub _pad0: u8,
    /// The measurement reported on.
    pub measurement_id: u32,
    /// Counts reports from 0.
    pub report_index: u64,
    /// Sorter CLOCK_MONOTONIC, ns.
    pub time_ns: u64,
    /// Events received.
    pub events_in: u64,
    /// Decisions per [`ReasonCode`], indexed by the code.
    pub decisions: [u64; MAX_REASONS],
    /// Drops per [`DropReason`], indexed by the code.
    pub drops: [u64; MAX_DROP_REASONS],
    /// Per class; entries ≥ `n_classes` are zero.
    pub classes: [ClassStats; MAX_CLASSES],
    /// Mixture-model changes adopted so far.
    pub model_changes: u64,
    /// The last adopted change (all zero while `model_changes` is 0).
    pub last_change: ModelChange,
    /// [`measurement_fields`] bits of the reported measurement that `measurement.overrides`
    /// replaced.
    pub measurement_overridden: u32,
    /// [`measurement_fields`] bits of the reported measurement that `measurement.defaults`
    /// filled in.
    pub measurement_defaulted: u32,
}

/// One fired sort pulse, as the gate publishes it for a DAQ or FPGA box
/// (`<prefix>/<instrument>/triggers`, zenoh).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.GateTrigger.v2")
)]
#[repr(C)]
pub struct GateTrigger {
    /// [`PROTO_VERSION`].
    pub version: u16,
    /// The gate's coincidence mode: 0 purity, 1 yield, 2 single.
    pub mode: u8,
    /// Population class of the sorted event (from its decision).
    pub class: i8,
    /// Echoed from the decision.
    pub measurement_id: u32,
    /// Echoed from the decision.
    pub event_index: u64,
    /// The event's acquisition timestamp, echoed.
    pub acq_timestamp_ns: u64,
    /// When the pulse was due: acquisition + transit delay − lead, CLOCK_MONOTONIC.
    pub target_ns: u64,
    /// When the gate fired it, its CLOCK_MONOTONIC.
    pub fired_ns: u64,
    /// Pulse width, ns.
    pub pulse_ns: u32,
    /// Zero.
    pub _pad0: u32,
}

// Sizes and alignments are part of the protocol (Python mirrors them).
const _: () = assert!(size_of::<PointU16>() == 4 && align_of::<PointU16>() == 2);
const _: () = assert!(size_of::<MeasurementInfo>() == 88 && align_of::<MeasurementInfo>() == 8);
const _: () = assert!(size_of::<ContourEvent>() == 16_424 && align_of::<ContourEvent>() == 8);
const _: () = assert!(size_of::<SortDecision>() == 72 && align_of::<SortDecision>() == 8);
const _: () = assert!(size_of::<ClassStats>() == 72 && align_of::<ClassStats>() == 8);
const _: () = assert!(size_of::<ModelChange>() == 280 && align_of::<ModelChange>() == 8);
const _: () = assert!(size_of::<PopulationReport>() == 1224 && align_of::<PopulationReport>() == 8);
const _: () =
    assert!(size_of::<MeasurementStatus>() == 256 && align_of::<MeasurementStatus>() == 8);
const _: () = assert!(size_of::<GateTrigger>() == 48 && align_of::<GateTrigger>() == 8);
const _: () = assert!(offset_of!(MeasurementStatus, message) == 72);
const _: () = assert!(offset_of!(PopulationReport, model_changes) == 928);
const _: () = assert!(offset_of!(PopulationReport, last_change) == 936);
const _: () = assert!(offset_of!(ContourEvent, points) == 40);
const _: () = assert!(offset_of!(PopulationReport, classes) == 352);

// ---------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------

/// A contour had more points than [`MAX_POINTS`]; nothing was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TooManyPoints {
    /// Points offered.
    pub got: usize,
}

impl core::fmt::Display for TooManyPoints {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "contour has {} points, more than the {MAX_POINTS} a ContourEvent holds",
            self.got
        )
    }
}

impl std::error::Error for TooManyPoints {}

/// Why bytes or a received value are not a valid message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum WireError {
    /// The byte count is not the type's size.
    Length {
        /// The type expected.
        type_name: &'static str,
        /// Its size.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// The `version` field is not [`PROTO_VERSION`].
    Version {
        /// The type expected.
        type_name: &'static str,
        /// The version found.
        got: u16,
    },
    /// `n_points` exceeds [`MAX_POINTS`].
    TooManyPoints {
        /// The `n_points` found.
        got: u32,
    },
    /// `n_classes` exceeds [`MAX_CLASSES`].
    TooManyClasses {
        /// The `n_classes` found.
        got: u8,
    },
    /// A trimmed ContourEvent payload's length is not 40 + 4·`n_points`.
    TrimmedLength {
        /// The `n_points` in the payload's header.
        n_points: u32,
        /// Bytes received.
        got: usize,
    },
}

impl core::fmt::Display for WireError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WireError::Length {
                type_name,
                expected,
                got,
            } => {
                write!(f, "{type_name}: expected {expected} bytes, got {got}")
            }
            WireError::Version { type_name, got } => {
                write!(
                    f,
                    "{type_name}: protocol version {got}, this build speaks {PROTO_VERSION}"
                )
            }
            WireError::TooManyPoints { got } => {
                write!(f, "ContourEvent: n_points {got} exceeds {MAX_POINTS}")
            }
            WireError::TooManyClasses { got } => {
                write!(f, "PopulationReport: n_classes {got} exceeds {MAX_CLASSES}")
            }
            WireError::TrimmedLength { n_points, got } => {
                write!(
                    f,
                    "ContourEvent: a trimmed payload with n_points {n_points} must have {} bytes (40 + 4 per point, at most {MAX_POINTS} points), got {got}",
                    CONTOUR_HEADER_LEN as u64 + 4 * u64::from(*n_points)
                )
            }
        }
    }
}

impl std::error::Error for WireError {}

// ---------------------------------------------------------------------------------------
// Wire trait: bytes in and out
// ---------------------------------------------------------------------------------------

mod sealed {
    pub trait Sealed {}
}

/// A top-level message type: plain old data with a documented layout.
///
/// Sealed: implemented only for the four message types of this crate, whose every bit
/// pattern is a valid value and which have no implicit padding.
pub trait Wire: Copy + sealed::Sealed + 'static {
    /// The versioned type name, identical to the iceoryx2 type name.
    const TYPE_NAME: &'static str;

    /// The `version` field.
    fn version(&self) -> u16;

    /// Checks what a receiver must check before using the value: the version, and for
    /// events and reports the used lengths.
    ///
    /// # Errors
    ///
    /// [`WireError::Version`] for a version other than [`PROTO_VERSION`],
    /// [`WireError::TooManyPoints`] / [`WireError::TooManyClasses`] for counts beyond
    /// the arrays.
    fn validate(&self) -> Result<(), WireError> {
        if self.version() != PROTO_VERSION {
            return Err(WireError::Version {
                type_name: Self::TYPE_NAME,
                got: self.version(),
            });
        }
        Ok(())
    }

    /// The value's bytes, exactly `size_of::<Self>()` of them, in memory (little-endian)
    /// order. No copy.
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: `Self` is one of the sealed repr(C) types below, all of whose bytes are
        // initialised: every padding byte is an explicit field (checked by the size
        // asserts and by the `no_implicit_padding` test). The slice borrows `self`.
        unsafe {
            core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>())
        }
    }

    /// Decodes bytes produced by [`as_bytes`](Self::as_bytes) (or by Python's
    /// `bytes(struct)`), any alignment, and [`validate`](Self::validate)s the result.
    ///
    /// # Errors
    ///
    /// [`WireError::Length`] if `bytes.len() != size_of::<Self>()`, otherwise whatever
    /// [`validate`](Self::validate) returns.
    fn from_bytes(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() != size_of::<Self>() {
            return Err(WireError::Length {
                type_name: Self::TYPE_NAME,
                expected: size_of::<Self>(),
                got: bytes.len(),
            });
        }
        // SAFETY: the length was checked; `read_unaligned` has no alignment requirement;
        // every bit pattern is a valid `Self` (integers, floats and arrays of them only).
        let v = unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<Self>()) };
        v.validate()?;
        Ok(v)
    }

    /// Overwrites `self` with `bytes` (any alignment), checking only the length — for a
    /// receiver that reuses one buffer and answers a bad version itself (the sorter
    /// replies `REJECT_VERSION`). Call [`validate`](Self::validate) before trusting the
    /// contents.
    ///
    /// # Errors
    ///
    /// [`WireError::Length`] if `bytes.len() != size_of::<Self>()`; `self` is then
    /// unchanged.
    fn copy_from_bytes(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        if bytes.len() != size_of::<Self>() {
            return Err(WireError::Length {
                type_name: Self::TYPE_NAME,
                expected: size_of::<Self>(),
                got: bytes.len(),
            });
        }
        // SAFETY: the length was checked; source and destination cannot overlap (one is
        // borrowed shared, the other exclusively); every bit pattern is a valid `Self`.
        unsafe {
            core::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                (self as *mut Self).cast::<u8>(),
                size_of::<Self>(),
            );
        }
        Ok(())
    }
}

impl sealed::Sealed for MeasurementInfo {}
impl sealed::Sealed for ContourEvent {}
impl sealed::Sealed for SortDecision {}
impl sealed::Sealed for PopulationReport {}
impl sealed::Sealed for MeasurementStatus {}
impl sealed::Sealed for GateTrigger {}

impl Wire for GateTrigger {
    const TYPE_NAME: &'static str = "guvsort.GateTrigger.v2";
    fn version(&self) -> u16 {
        self.version
    }
}

impl Wire for MeasurementStatus {
    const TYPE_NAME: &'static str = "guvsort.MeasurementStatus.v2";
    fn version(&self) -> u16 {
        self.version
    }
}

impl Wire for MeasurementInfo {
    const TYPE_NAME: &'static str = "guvsort.MeasurementInfo.v2";
    fn version(&self) -> u16 {
        self.version
    }
}

impl Wire for ContourEvent {
    const TYPE_NAME: &'static str = "guvsort.ContourEvent.v2";
    fn version(&self) -> u16 {
        self.version
    }
    fn validate(&self) -> Result<(), WireError> {
        if self.version != PROTO_VERSION {
            return Err(WireError::Version {
                type_name: Self::TYPE_NAME,
                got: self.version,
            });
        }
        if self.n_points as usize > MAX_POINTS {
            return Err(WireError::TooManyPoints { got: self.n_points });
        }
        Ok(())
    }
}

impl Wire for SortDecision {
    const TYPE_NAME: &'static str = "guvsort.SortDecision.v2";
    fn version(&self) -> u16 {
        self.version
    }
}

impl Wire for PopulationReport {
    const TYPE_NAME: &'static str = "guvsort.PopulationReport.v2";
    fn version(&self) -> u16 {
        self.version
    }
    fn validate(&self) -> Result<(), WireError> {
        if self.version != PROTO_VERSION {
            return Err(WireError::Version {
                type_name: Self::TYPE_NAME,
                got: self.version,
            });
        }
        if self.n_classes as usize > MAX_CLASSES {
            return Err(WireError::TooManyClasses {
                got: self.n_classes,
            });
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Constructors and helpers
// ---------------------------------------------------------------------------------------

impl MeasurementInfo {
    /// A measurement with the given id and numbers; temperature and viscosity unknown
    /// (NaN), medium unknown, empty instrument id.
    pub fn new(
        measurement_id: u32,
        pixel_size_um: f64,
        flow_rate_ul_s: f64,
        channel_width_um: f64,
    ) -> Self {
        MeasurementInfo {
            version: PROTO_VERSION,
            medium: MediumCode::Unknown.code(),
            _pad0: 0,
            measurement_id,
            pixel_size_um,
            flow_rate_ul_s,
            channel_width_um,
            temperature_c: f64::NAN,
            viscosity_mpa_s: f64::NAN,
            roi_width: 0,
            roi_height: 0,
            _pad1: 0,
            instrument_id: [0; INSTRUMENT_ID_LEN],
        }
    }

    /// Sets the instrument id (ASCII, NUL-padded).
    ///
    /// # Errors
    ///
    /// Returns the id back if it is not ASCII, contains NUL, or is longer than
    /// [`INSTRUMENT_ID_LEN`] bytes; nothing is changed then.
    pub fn set_instrument_id<'a>(&mut self, id: &'a str) -> Result<(), &'a str> {
        if !id.is_ascii() || id.len() > INSTRUMENT_ID_LEN || id.bytes().any(|b| b == 0) {
            return Err(id);
        }
        self.instrument_id = [0; INSTRUMENT_ID_LEN];
        self.instrument_id[..id.len()].copy_from_slice(id.as_bytes());
        Ok(())
    }

    /// The instrument id up to the first NUL; `None` if those bytes are not ASCII.
    pub fn instrument_id(&self) -> Option<&str> {
        let end = self
            .instrument_id
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(INSTRUMENT_ID_LEN);
        let s = &self.instrument_id[..end];
        if s.is_ascii() {
            core::str::from_utf8(s).ok()
        } else {
            None
        }
    }

    /// The medium; `None` for a code this version does not know.
    pub fn medium(&self) -> Option<MediumCode> {
        MediumCode::from_repr(self.medium)
    }
}

impl ContourEvent {
    /// An event with no points; all point slots zero.
    pub fn new(measurement_id: u32, event_index: u64, timestamp_ns: u64, frame: u64) -> Self {
        ContourEvent {
            version: PROTO_VERSION,
            flags: 0,
            measurement_id,
            event_index,
            timestamp_ns,
            frame,
            n_points: 0,
            _pad0: 0,
            points: [PointU16::default(); MAX_POINTS],
        }
    }

    /// Writes the contour and `n_points`. Slots beyond the new contour are left as they
    /// were (use [`clear_points`](Self::clear_points) for zeros); receivers read only
    /// `n_points` entries.
    ///
    /// # Errors
    ///
    /// [`TooManyPoints`] if `points.len() > MAX_POINTS`; the event is then unchanged —
    /// a contour is never silently truncated.
    pub fn set_points(&mut self, points: &[(u16, u16)]) -> Result<(), TooManyPoints> {
        if points.len() > MAX_POINTS {
            return Err(TooManyPoints { got: points.len() });
        }
        for (slot, &(x, y)) in self.points.iter_mut().zip(points) {
            *slot = PointU16 { x, y };
        }
        self.n_points = points.len() as u32;
        Ok(())
    }

    /// Zeroes every point slot and sets `n_points` to 0.
    pub fn clear_points(&mut self) {
        self.points = [PointU16::default(); MAX_POINTS];
        self.n_points = 0;
    }

    /// The used points; at most [`MAX_POINTS`] even if `n_points` claims more (call
    /// [`Wire::validate`] to reject such an event).
    pub fn points(&self) -> &[PointU16] {
        &self.points[..(self.n_points as usize).min(MAX_POINTS)]
    }
}

impl SortDecision {
    /// A decision for an event, all numbers absent (flags 0), class −1, timestamps 0.
    pub fn new(event: &ContourEvent, verdict: Verdict, reason: ReasonCode) -> Self {
        SortDecision {
            version: PROTO_VERSION,
            verdict: verdict.code(),
            class: -1,
            measurement_id: event.measurement_id,
            event_index: event.event_index,
            reason: reason.code(),
            _pad0: 0,
            flags: 0,
            posterior: 0.0,
            deform_corrected: 0.0,
            ln_k: 0.0,
            area_um: 0.0,
            _pad1: 0,
            recv_ns: 0,
            send_ns: 0,
            acq_timestamp_ns: event.timestamp_ns,
        }
    }

    /// The verdict; `None` for an unknown code.
    pub fn verdict(&self) -> Option<Verdict> {
        Verdict::from_repr(self.verdict)
    }

    /// The reason; `None` for an unknown code.
    pub fn reason(&self) -> Option<ReasonCode> {
        ReasonCode::from_u16(self.reason)
    }

    /// `ln_k` if [`decision_flags::HAS_LN_K`] is set.
    pub fn ln_k(&self) -> Option<f64> {
        (self.flags & decision_flags::HAS_LN_K != 0).then_some(self.ln_k)
    }

    /// Sets `ln_k` and its flag; a non-finite value clears both (never NaN on the wire).
    pub fn set_ln_k(&mut self, v: Option<f64>) {
        match v.filter(|x| x.is_finite()) {
            Some(x) => {
                self.ln_k = x;
                self.flags |= decision_flags::HAS_LN_K;
            }
            None => {
                self.ln_k = 0.0;
                self.flags &= !decision_flags::HAS_LN_K;
            }
        }
    }
}

impl PopulationReport {
    /// An empty report: no classes, all counters zero.
    pub fn new(measurement_id: u32, report_index: u64, time_ns: u64) -> Self {
        PopulationReport {
            version: PROTO_VERSION,
            n_classes: 0,
            _pad0: 0,
            measurement_id,
            report_index,
            time_ns,
            events_in: 0,
            decisions: [0; MAX_REASONS],
            drops: [0; MAX_DROP_REASONS],
            classes: [ClassStats::default(); MAX_CLASSES],
            model_changes: 0,
            last_change: ModelChange::default(),
            measurement_overridden: 0,
            measurement_defaulted: 0,
        }
    }

    /// The valid classes (the first `n_classes`, at most [`MAX_CLASSES`]).
    pub fn classes(&self) -> &[ClassStats] {
        &self.classes[..(self.n_classes as usize).min(MAX_CLASSES)]
    }

    /// Decisions counted for a reason.
    pub fn decisions_for(&self, r: ReasonCode) -> u64 {
        self.decisions[r.code() as usize]
    }

    /// Drops counted for a reason.
    pub fn drops_for(&self, r: DropReason) -> u64 {
        self.drops[r.code() as usize]
    }
}

impl MeasurementStatus {
    /// A status for `measurement_id`: every number 0.0, no bits, empty message.
    pub fn new(measurement_id: u32, state: MeasurementState, field: MeasurementField) -> Self {
        MeasurementStatus {
            version: PROTO_VERSION,
            state: state.code(),
            field: field.code(),
            measurement_id,
            time_ns: 0,
            overridden: 0,
            defaulted: 0,
            pixel_size_um: 0.0,
            flow_rate_ul_s: 0.0,
            channel_width_um: 0.0,
            temperature_c: 0.0,
            viscosity_mpa_s: 0.0,
            flags: 0,
            _pad0: 0,
            message: [0; STATUS_MESSAGE_LEN],
        }
    }

    /// The state; `None` for an unknown code.
    pub fn state(&self) -> Option<MeasurementState> {
        MeasurementState::from_repr(self.state)
    }

    /// The field; `None` for an unknown code.
    pub fn field(&self) -> Option<MeasurementField> {
        MeasurementField::from_repr(self.field)
    }

    /// Writes `text` into `message`, NUL-padded; a longer text is cut at a character
    /// boundary to fit (the message is a human-readable explanation, the codes carry the
    /// meaning).
    pub fn set_message(&mut self, text: &str) {
        let mut end = text.len().min(STATUS_MESSAGE_LEN);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.message = [0; STATUS_MESSAGE_LEN];
        self.message[..end].copy_from_slice(&text.as_bytes()[..end]);
    }

    /// The message up to the first NUL (invalid UTF-8 replaced).
    pub fn message(&self) -> String {
        let end = self
            .message
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(STATUS_MESSAGE_LEN);
        String::from_utf8_lossy(&self.message[..end]).into_owned()
    }
}

/// Bytes of a [`ContourEvent`] before its `points`: a trimmed payload is this header
/// plus 4 bytes per used point.
pub const CONTOUR_HEADER_LEN: usize = 40;
const _: () = assert!(offset_of!(ContourEvent, points) == CONTOUR_HEADER_LEN);

impl ContourEvent {
    /// The header and the `n_points` used points only (40 + 4·n bytes, at most the whole
    /// struct): what zenoh carries. No copy.
    pub fn trimmed_bytes(&self) -> &[u8] {
        let n = (self.n_points as usize).min(MAX_POINTS);
        &self.as_bytes()[..CONTOUR_HEADER_LEN + 4 * n]
    }

    /// Overwrites the header and the used points with a payload that is either the whole
    /// struct or trimmed ([`trimmed_bytes`](Self::trimmed_bytes)): 40 + 4·n bytes with
    /// n = the `n_points` in its header. Slots beyond the new `n_points` that the
    /// previous contour used are zeroed, so a buffer that starts zeroed decodes a trimmed
    /// payload to the same value as the whole struct its sender zeroed (receivers read
    /// only `n_points` anyway). Checks only lengths; call [`Wire::validate`] for the
    /// version.
    ///
    /// # Errors
    ///
    /// [`WireError::Length`] for a payload shorter than the header or longer than the
    /// struct, [`WireError::TrimmedLength`] when a trimmed payload's length does not
    /// match its `n_points`; `self` is then unchanged.
    pub fn copy_from_payload(&mut self, bytes: &[u8]) -> Result<(), WireError> {
        if bytes.len() == size_of::<Self>() {
            return self.copy_from_bytes(bytes);
        }
        if bytes.len() < CONTOUR_HEADER_LEN || bytes.len() > size_of::<Self>() {
            return Err(WireError::Length {
                type_name: Self::TYPE_NAME,
                expected: size_of::<Self>(),
                got: bytes.len(),
            });
        }
        let n_points = u32::from_le_bytes(bytes[32..36].try_into().expect("4 bytes"));
        if (n_points as usize) > MAX_POINTS
            || bytes.len() != CONTOUR_HEADER_LEN + 4 * n_points as usize
        {
            return Err(WireError::TrimmedLength {
                n_points,
                got: bytes.len(),
            });
        }
        let before = (self.n_points as usize).min(MAX_POINTS);
        // SAFETY: `bytes.len()` ≤ size_of::<Self>() was checked; every bit pattern of the
        // prefix is valid (integers only); source and destination cannot overlap.
        unsafe {
            core::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                (self as *mut Self).cast::<u8>(),
                bytes.len(),
            );
        }
        let now = n_points as usize;
        if before > now {
            self.points[now..before].fill(PointU16::default());
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Cold path: owned, serde-friendly summary
// ---------------------------------------------------------------------------------------

/// One class of a [`PopulationSummary`]; absent numbers are `None`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassSummary {
    /// Class index.
    pub class: u8,
    /// Events assigned.
    pub n: u64,
    /// Mixture weight.
    pub weight: f64,
    /// Mean of ln K.
    pub lnk_mean: f64,
    /// SD of ln K.
    pub lnk_sd: f64,
    /// Running K, N/m; `None` = not yet available ([`class_flags::NO_K_RUNNING`]).
    pub k_running: Option<f64>,
    /// Lower confidence limit, N/m; `None` = unbounded.
    pub k_ci_lo: Option<f64>,
    /// Upper confidence limit, N/m; `None` = unbounded.
    pub k_ci_hi: Option<f64>,
    /// Median direct K, N/m; `None` = not yet available.
    pub k_direct_median: Option<f64>,
}

/// An owned, self-describing form of a [`PopulationReport`] for logs, files and
/// postcard/JSON: reasons by name, absent numbers as `None`, zero counters omitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PopulationSummary {
    /// Protocol version of the source report.
    pub version: u16,
    /// Measurement.
    pub measurement_id: u32,
    /// Report counter.
    pub report_index: u64,
    /// Sorter CLOCK_MONOTONIC, ns.
    pub time_ns: u64,
    /// Events received.
    pub events_in: u64,
    /// `(reason name, count)` for every non-zero decision counter (unknown codes as
    /// `"CODE_<n>"`).
    pub decisions: Vec<(String, u64)>,
    /// `(drop reason name, count)` for every non-zero drop counter.
    pub drops: Vec<(String, u64)>,
    /// Valid classes.
    pub classes: Vec<ClassSummary>,
    /// Mixture-model changes the sorter adopted so far.
    #[serde(default)]
    pub model_changes: u64,
    /// The last one, `None` while there was none.
    #[serde(default)]
    pub last_change: Option<ModelChangeSummary>,
}

/// [`ModelChange`] in owned form: ln K means and weights per class of the old and the
/// new model (only the valid entries).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelChangeSummary {
    pub at_event: u64,
    pub snapshot_events: u32,
    pub ll_gain_nats: f64,
    pub old_mean: Vec<f64>,
    pub old_weight: Vec<f64>,
    pub new_mean: Vec<f64>,
    pub new_weight: Vec<f64>,
}

impl From<&ModelChange> for ModelChangeSummary {
    fn from(c: &ModelChange) -> Self {
        let (o, n) = (
            (c.old_n as usize).min(MAX_CLASSES),
            (c.new_n as usize).min(MAX_CLASSES),
        );
        ModelChangeSummary {
            at_event: c.at_event,
            snapshot_events: c.snapshot_events,
            ll_gain_nats: c.ll_gain_nats,
            old_mean: c.old_mean[..o].to_vec(),
            old_weight: c.old_weight[..o].to_vec(),
            new_mean: c.new_mean[..n].to_vec(),
            new_weight: c.new_weight[..n].to_vec(),
        }
    }
}

impl From<&PopulationReport> for PopulationSummary {
    fn from(r: &PopulationReport) -> Self {
        let name_reason = |i: usize| {
            ReasonCode::from_u16(i as u16)
                .map_or_else(|| format!("CODE_{i}"), |c| c.name().to_owned())
        };
        let name_drop = |i: usize| {
            DropReason::from_repr(i as u8)
                .map_or_else(|| format!("CODE_{i}"), |c| c.name().to_owned())
        };
        PopulationSummary {
            model_changes: r.model_changes,
            last_change: (r.model_changes > 0).then(|| ModelChangeSummary::from(&r.last_change)),
            version: r.version,
            measurement_id: r.measurement_id,
            report_index: r.report_index,
            time_ns: r.time_ns,
            events_in: r.events_in,
            decisions: r
                .decisions
                .iter()
                .enumerate()
                .filter(|(_, &n)| n != 0)
                .map(|(i, &n)| (name_reason(i), n))
                .collect(),
            drops: r
                .drops
                .iter()
                .enumerate()
                .filter(|(_, &n)| n != 0)
                .map(|(i, &n)| (name_drop(i), n))
                .collect(),
            classes: r
                .classes()
                .iter()
                .enumerate()
                .filter(|(_, c)| c.flags & class_flags::VALID != 0)
                .map(|(i, c)| ClassSummary {
                    class: i as u8,
                    n: c.n,
                    weight: c.weight,
                    lnk_mean: c.lnk_mean,
                    lnk_sd: c.lnk_sd,
                    k_running: c.running_k(),
                    k_ci_lo: c.ci_lo(),
                    k_ci_hi: c.ci_hi(),
                    k_direct_median: c.direct_median(),
                })
                .collect(),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Layout description, computed from the definitions
// ---------------------------------------------------------------------------------------

/// One field of a [`TypeLayout`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldLayout {
    /// Field name as in Rust (and in a mirroring ctypes Structure).
    pub name: &'static str,
    /// Byte offset.
    pub offset: usize,
    /// Byte size.
    pub size: usize,
    /// Type, e.g. `"u16"`, `"[PointU16; 4096]"`.
    pub ty: &'static str,
    /// Unit, `"-"` if none.
    pub unit: &'static str,
    /// What the field means.
    pub meaning: &'static str,
    /// The enum (`"ReasonCode"`) or flag set (`"decision_flags"`) whose values the field
    /// holds (for an array: each element), if any.
    pub codes: Option<&'static str>,
    /// For an array: what an index means (e.g. `"ReasonCode value"`).
    pub index: Option<&'static str>,
}

/// Layout of one wire type.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TypeLayout {
    /// Rust name.
    pub name: &'static str,
    /// Versioned type name (iceoryx2 `type_name`, Python `type_name()`).
    pub type_name: &'static str,
    /// `size_of`.
    pub size: usize,
    /// `align_of`.
    pub align: usize,
    /// What the type is for: direction and when it is sent.
    pub meaning: &'static str,
    /// Fields in offset order.
    pub fields: Vec<FieldLayout>,
}

fn field_size<T, F>(_: fn(&T) -> &F) -> usize {
    size_of::<F>()
}

const fn opt(s: &'static str) -> Option<&'static str> {
    if s.is_empty() {
        None
    } else {
        Some(s)
    }
}

macro_rules! layout {
    ($t:ty, $tn:expr, $meaning:expr, [ $( ($f:ident, $ty:expr, $unit:expr, $codes:expr, $index:expr, $m:expr) ),+ $(,)? ]) => {
        TypeLayout {
            name: stringify!($t),
            type_name: $tn,
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            meaning: $meaning,
            fields: vec![ $( FieldLayout {
                name: stringify!($f),
                offset: offset_of!($t, $f),
                size: field_size::<$t, _>(|v| &v.$f),
                ty: $ty,
                unit: $unit,
                meaning: $m,
                codes: opt($codes),
                index: opt($index),
            } ),+ ],
        }
    };
}

const VERSION_MEANING: &str = "PROTO_VERSION; a receiver refuses any other value";
const PAD: &str = "padding: write 0, ignore on receipt";

/// Layouts of all wire types (including the nested [`PointU16`], [`ClassStats`] and
/// [`ModelChange`]), computed from the type definitions, with every field's unit and
/// meaning, for `guvsort proto --layout [--json]` and for writing a matching mirror.
pub fn layouts() -> Vec<TypeLayout> {
    vec![
        layout!(
            PointU16,
            "guvsort.PointU16.v2",
            "one contour point (element of ContourEvent.points)",
            [
                (x, "u16", "px", "", "", "column in the ROI, 0 = left edge; < MeasurementInfo.roi_width when declared"),
                (y, "u16", "px", "", "", "row in the ROI, 0 = top edge; < MeasurementInfo.roi_height when declared"),
            ]
        ),
        layout!(
            MeasurementInfo,
            MeasurementInfo::TYPE_NAME,
            "acquisition -> sorter: the measurement's metadata, before its first event and again on any change (see the measurement contract)",
            [
                (version, "u16", "-", "", "", VERSION_MEANING),
                (medium, "u8", "-", "MediumCode", "", "the medium, for the viscosity model; 0 = unknown (then viscosity_mpa_s must be given)"),
                (_pad0, "u8", "-", "", "", PAD),
                (measurement_id, "u32", "-", "", "", "identifies the measurement; events refer to it; any value, a new one per measurement"),
                (pixel_size_um, "f64", "um/px", "", "", "pixel size; required, > 0"),
                (flow_rate_ul_s, "f64", "uL/s", "", "", "total flow rate (sample + sheath); required, > 0"),
                (channel_width_um, "f64", "um", "", "", "channel width; required, > 0"),
                (temperature_c, "f64", "degC", "", "", "temperature; NaN = unknown (needed to compute the viscosity from the medium)"),
                (viscosity_mpa_s, "f64", "mPa*s", "", "", "viscosity; NaN = compute it from medium and temperature"),
                (roi_width, "u16", "px", "", "", "ROI width; 0 = not declared; when declared, a point with x >= roi_width rejects its event (REJECT_CONTOUR)"),
                (roi_height, "u16", "px", "", "", "ROI height; 0 = not declared; when declared, a point with y >= roi_height rejects its event (REJECT_CONTOUR)"),
                (_pad1, "u32", "-", "", "", PAD),
                (instrument_id, "[u8; 32]", "-", "", "byte of an ASCII string", "instrument name, ASCII, NUL-padded; informational (the service names select the instrument; the sorter does not check it)"),
            ]
        ),
        layout!(
            ContourEvent,
            ContourEvent::TYPE_NAME,
            "acquisition -> sorter: one traced vesicle contour; exactly one SortDecision comes back (or a counted drop)",
            [
                (version, "u16", "-", "", "", VERSION_MEANING),
                (flags, "u16", "-", "contour_event_flags", "", "no bits defined: send 0"),
                (measurement_id, "u32", "-", "", "", "the MeasurementInfo this event belongs to"),
                (event_index, "u64", "-", "", "", "per measurement, any start, up by exactly 1 per event (see the index contract)"),
                (timestamp_ns, "u64", "ns", "", "", "acquisition time of the frame, CLOCK_MONOTONIC of the sorter's host (see the clock contract); the deadline counts from it"),
                (frame, "u64", "-", "", "", "camera frame number; free (not checked, recorded)"),
                (n_points, "u32", "-", "", "", "used entries of points, <= MAX_POINTS"),
                (_pad0, "u32", "-", "", "", PAD),
                (points, "[PointU16; 4096]", "px", "", "point number along the contour; only the first n_points are read", "the contour (see the contour contract); on zenoh the payload may end after the n_points used"),
            ]
        ),
        layout!(
            SortDecision,
            SortDecision::TYPE_NAME,
            "sorter -> gate: exactly one per event",
            [
                (version, "u16", "-", "", "", VERSION_MEANING),
                (verdict, "u8", "-", "Verdict", "", "what the gate does"),
                (class, "i8", "-", "", "", "population class label (index into PopulationReport.classes), -1 = none (warm-up, rejects, no mixture stage)"),
                (measurement_id, "u32", "-", "", "", "echoed from the event"),
                (event_index, "u64", "-", "", "", "echoed from the event"),
                (reason, "u16", "-", "ReasonCode", "", "why this verdict"),
                (_pad0, "u16", "-", "", "", PAD),
                (flags, "u32", "-", "decision_flags", "", "which of the numbers below are present"),
                (posterior, "f32", "-", "", "", "posterior probability of class, 0..1 (HAS_POSTERIOR)"),
                (deform_corrected, "f32", "-", "", "", "deformation after pixelation correction (HAS_DEFORM)"),
                (ln_k, "f64", "ln(N/m)", "", "", "ln of K from the direct law (HAS_LN_K)"),
                (area_um, "f32", "um^2", "", "", "convex-hull area (HAS_AREA)"),
                (_pad1, "u32", "-", "", "", PAD),
                (recv_ns, "u64", "ns", "", "", "sorter's CLOCK_MONOTONIC when the event was taken from the transport"),
                (send_ns, "u64", "ns", "", "", "sorter's CLOCK_MONOTONIC just before the decision was sent"),
                (acq_timestamp_ns, "u64", "ns", "", "", "ContourEvent.timestamp_ns, echoed"),
            ]
        ),
        layout!(
            ClassStats,
            "guvsort.ClassStats.v2",
            "one population class (element of PopulationReport.classes)",
            [
                (flags, "u32", "-", "class_flags", "", "validity and absent numbers"),
                (_pad0, "u32", "-", "", "", PAD),
                (n, "u64", "-", "", "", "events assigned to the class"),
                (weight, "f64", "-", "", "", "mixture weight, 0..1 (1 without a mixture)"),
                (lnk_mean, "f64", "ln(N/m)", "", "", "mean of ln K (mixture component)"),
                (lnk_sd, "f64", "ln(N/m)", "", "", "standard deviation of ln K (mixture component)"),
                (k_running, "f64", "N/m", "", "", "running collective-law K (NO_K_RUNNING: absent)"),
                (k_ci_lo, "f64", "N/m", "", "", "lower 95 % confidence limit of K (CI_LO_UNBOUNDED: absent)"),
                (k_ci_hi, "f64", "N/m", "", "", "upper 95 % confidence limit of K (CI_HI_UNBOUNDED: absent)"),
                (k_direct_median, "f64", "N/m", "", "", "median of per-event direct-law K (NO_DIRECT_MEDIAN: absent)"),
            ]
        ),
        layout!(
            ModelChange,
            "guvsort.ModelChange.v2",
            "an adopted mixture-model change (PopulationReport.last_change)",
            [
                (at_event, "u64", "-", "", "", "events_in (sorter's count) when the change was adopted; 0 = no change yet"),
                (snapshot_events, "u32", "-", "", "", "events of the refit's snapshot (reservoir) the comparison was made on"),
                (old_n, "u8", "-", "", "", "components of the old model (<= MAX_CLASSES)"),
                (new_n, "u8", "-", "", "", "components of the new model (<= MAX_CLASSES)"),
                (_pad, "[u8; 2]", "-", "", "byte", PAD),
                (ll_gain_nats, "f64", "nat", "", "", "log-likelihood gain of the new model over the local optimum of the old one on the snapshot, total"),
                (old_mean, "[f64; 8]", "ln(N/m)", "", "class label; entries >= old_n are 0", "ln K means of the old model"),
                (old_weight, "[f64; 8]", "-", "", "class label; entries >= old_n are 0", "weights of the old model"),
                (new_mean, "[f64; 8]", "ln(N/m)", "", "class label; entries >= new_n are 0", "ln K means of the new model"),
                (new_weight, "[f64; 8]", "-", "", "class label; entries >= new_n are 0", "weights of the new model"),
            ]
        ),
        layout!(
            PopulationReport,
            PopulationReport::TYPE_NAME,
            "sorter -> monitor: running populations and counters, every population.report_interval_ms and at shutdown",
            [
                (version, "u16", "-", "", "", VERSION_MEANING),
                (n_classes, "u8", "-", "", "", "valid entries of classes, <= MAX_CLASSES"),
                (_pad0, "u8", "-", "", "", PAD),
                (measurement_id, "u32", "-", "", "", "the measurement last announced and accepted"),
                (report_index, "u64", "-", "", "", "counts reports from 0 (continues across a resumed state)"),
                (time_ns, "u64", "ns", "", "", "sorter's CLOCK_MONOTONIC"),
                (events_in, "u64", "-", "", "", "events received (decided + dropped)"),
                (decisions, "[u64; 32]", "-", "", "ReasonCode value", "decisions per reason; events_in = sum(decisions) + sum(drops)"),
                (drops, "[u64; 8]", "-", "", "DropReason value", "events lost per drop reason (RECEIVER_FULL counts decision copies, not events)"),
                (classes, "[ClassStats; 8]", "-", "", "class label (SortDecision.class); entries >= n_classes are zero", "per class"),
                (model_changes, "u64", "-", "", "", "mixture-model changes adopted so far"),
                (last_change, "ModelChange", "-", "", "", "the last adopted change (zero while model_changes is 0)"),
                (measurement_overridden, "u32", "-", "measurement_fields", "", "fields of the reported measurement that measurement.overrides replaced"),
                (measurement_defaulted, "u32", "-", "measurement_fields", "", "fields of the reported measurement that measurement.defaults filled in"),
            ]
        ),
        layout!(
            MeasurementStatus,
            MeasurementStatus::TYPE_NAME,
            "sorter -> acquisition: the answer to each MeasurementInfo received",
            [
                (version, "u16", "-", "", "", VERSION_MEANING),
                (state, "u8", "-", "MeasurementState", "", "accepted or rejected"),
                (field, "u8", "-", "MeasurementField", "", "the MeasurementInfo field a rejection is about (NONE when accepted)"),
                (measurement_id, "u32", "-", "", "", "the MeasurementInfo answered"),
                (time_ns, "u64", "ns", "", "", "sorter's CLOCK_MONOTONIC"),
                (overridden, "u32", "-", "measurement_fields", "", "values the scene config's measurement.overrides replaced, whatever the acquisition sent"),
                (defaulted, "u32", "-", "measurement_fields", "", "values the acquisition left unknown that measurement.defaults filled in"),
                (pixel_size_um, "f64", "um/px", "", "", "effective pixel size (0.0 when rejected)"),
                (flow_rate_ul_s, "f64", "uL/s", "", "", "effective flow rate (0.0 when rejected)"),
                (channel_width_um, "f64", "um", "", "", "effective channel width (0.0 when rejected)"),
                (temperature_c, "f64", "degC", "", "", "effective temperature (HAS_TEMPERATURE; else 0.0)"),
                (viscosity_mpa_s, "f64", "mPa*s", "", "", "effective viscosity (0.0 when rejected)"),
                (flags, "u32", "-", "status_flags", "", "how the values were obtained"),
                (_pad0, "u32", "-", "", "", PAD),
                (message, "[u8; 184]", "-", "", "byte of a UTF-8 string", "NUL-padded text: why it was rejected (naming the field and the scene-config key), or what was overridden or defaulted"),
            ]
        ),
        layout!(
            GateTrigger,
            GateTrigger::TYPE_NAME,
            "gate -> DAQ / FPGA: one per fired sort pulse",
            [
                (version, "u16", "-", "", "", VERSION_MEANING),
                (mode, "u8", "-", "", "", "the gate's coincidence mode: 0 purity, 1 yield, 2 single"),
                (class, "i8", "-", "", "", "population class of the sorted event (SortDecision.class)"),
                (measurement_id, "u32", "-", "", "", "echoed from the decision"),
                (event_index, "u64", "-", "", "", "echoed from the decision"),
                (acq_timestamp_ns, "u64", "ns", "", "", "the event's acquisition timestamp (SortDecision.acq_timestamp_ns)"),
                (target_ns, "u64", "ns", "", "", "when the pulse was due: acquisition + transit delay - lead, CLOCK_MONOTONIC"),
                (fired_ns, "u64", "ns", "", "", "when the gate fired it, the gate's CLOCK_MONOTONIC"),
                (pulse_ns, "u32", "ns", "", "", "pulse width"),
                (_pad0, "u32", "-", "", "", PAD),
            ]
        ),
    ]
}

/// The contracts a peer must keep beyond the byte layout, as `(topic, text)`; printed by
/// `guvsort proto --layout` and in its JSON (`contracts`).
pub const CONTRACTS: &[(&str, &str)] = &[
    ("byte_order", "Little-endian, IEEE 754 floats. Every _pad field is written as 0. Fields are at the offsets of the layout; there is no implicit padding."),
    ("version", "Every message starts with version: u16 = PROTO_VERSION, and every iceoryx2 type name ends in .v<PROTO_VERSION>. A receiver refuses other versions (the sorter answers an event of another version with REJECT_VERSION, a MeasurementInfo of another version with a rejected MeasurementStatus); iceoryx2 refuses a port whose type name differs."),
    ("enums_and_flags", "Enums travel as plain integers of the field's width; a receiver treats unknown values as unknown, not as errors. Flag bits not listed are 0 and reserved."),
    ("absent_numbers", "SortDecision and PopulationReport never carry NaN: a number that was not computed is 0.0 and its flag bit says it is absent. NaN appears only in MeasurementInfo (temperature_c, viscosity_mpa_s), where it means unknown."),
    ("contour", "points[0..n_points] is the traced outline, in tracing order (either direction), pixel coordinates x = column, y = row of the ROI. The outline is closed implicitly: do not repeat the first point at the end (a repeated point costs nothing but is not needed). At least 3 non-collinear points, else REJECT_CONTOUR. u16 coordinates, never negative."),
    ("clock", "ContourEvent.timestamp_ns is CLOCK_MONOTONIC in ns of the host the sorter runs on (Linux: clock_gettime(CLOCK_MONOTONIC), Python: time.monotonic_ns()), taken when the frame was captured. The sorter's deadline (policy.deadline_us) counts from it; for a feed whose clock is not comparable (another host over zenoh) set transport.acquisition_clock = \"foreign\" and the deadline counts from receipt; an event stamped 0 (not stamped) also counts from receipt. SortDecision.recv_ns/send_ns and PopulationReport.time_ns are the sorter's CLOCK_MONOTONIC; acq_timestamp_ns echoes timestamp_ns."),
    ("event_index", "Per measurement, event_index starts anywhere and goes up by exactly 1 per event sent; a gap counts the missing indices as SEQUENCE_GAP drops, an index at or below one already decided gets DUPLICATE_INDEX. Camera frame numbers (and Shape-In's index_online, which has gaps) belong in frame, which is free."),
    ("measurement", "Publish the MeasurementInfo before the measurement's first event, and again whenever something changes (same measurement_id: it replaces the old one). iceoryx2 keeps the last one for a sorter that starts later; zenoh keeps nothing: publish it again when a sorter appears (matching status) or periodically. The sorter answers every MeasurementInfo with a MeasurementStatus (accepted, or rejected naming the field); events of a rejected or unannounced measurement get UNKNOWN_MEASUREMENT. NaN temperature with NaN viscosity and a known medium: the viscosity cannot be computed and the measurement is rejected unless the scene config gives measurement.defaults.temperature_c or measurement.defaults.viscosity_mpa_s."),
    ("decisions", "Every ContourEvent gets exactly one SortDecision, or is counted under a DropReason in the PopulationReport: events_in = sum(decisions) + sum(drops except RECEIVER_FULL)."),
];

/// How a client opens one iceoryx2 service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "pattern", rename_all = "snake_case")]
pub enum Iceoryx2Service {
    /// A publish-subscribe service: every setting a port must request. A port that asks
    /// for other settings than the service was created with is refused; the first
    /// process creates the service with these.
    PublishSubscribe {
        /// Samples kept for late subscribers (`history_size`).
        history: usize,
        /// Samples a subscriber holds before overflow (`subscriber_max_buffer_size`, and a
        /// subscriber's `buffer_size`).
        buffer: usize,
        /// `enable_safe_overflow`: a full subscriber loses its oldest sample; `false`: the
        /// publisher discards the new sample for that subscriber (and counts it).
        safe_overflow: bool,
        /// `max_subscribers`.
        max_subscribers: usize,
        /// `max_publishers`.
        max_publishers: usize,
        /// `max_nodes`.
        max_nodes: usize,
    },
    /// An event (notification) service: every setting a port must request.
    Event {
        /// `max_notifiers`.
        max_notifiers: usize,
        /// `max_listeners`.
        max_listeners: usize,
        /// `max_nodes`.
        max_nodes: usize,
        /// `event_id_max_value`.
        event_id_max_value: usize,
        /// The event id to notify with (any id ≤ `event_id_max_value` wakes the sorter;
        /// guvsort's own publishers use this one).
        notify_event_id: usize,
    },
}

/// How a zenoh key expression is published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ZenohKey {
    /// `"reliable"` (zenoh's default; the per-publisher setting is unstable API).
    pub reliability: &'static str,
    /// Congestion control of the publisher: `"block"` or `"drop"`.
    pub congestion_control: &'static str,
    /// Priority of the publisher (zenoh `Priority` name).
    pub priority: &'static str,
    /// Express (no batching).
    pub express: bool,
    /// What else a publisher or subscriber must know.
    pub note: &'static str,
}

/// One service (iceoryx2) / key expression (zenoh) of an instrument.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ServiceSpec {
    /// Short name: `events`, `events_notify`, `measurements`, …
    pub kind: &'static str,
    /// The name pattern, `{prefix}/{instrument}/…` (default prefix `guvsort`).
    pub name: &'static str,
    /// Payload type name (`None` for the event service).
    pub payload: Option<&'static str>,
    /// Who publishes (notifies) and who subscribes (listens).
    pub direction: &'static str,
    /// What a client must do with it.
    pub client: &'static str,
    /// iceoryx2 settings.
    pub iceoryx2: Iceoryx2Service,
    /// zenoh settings (`None`: iceoryx2 only).
    pub zenoh: Option<ZenohKey>,
}

const fn pubsub(
    history: usize,
    buffer: usize,
    safe_overflow: bool,
    max_subscribers: usize,
    max_publishers: usize,
    max_nodes: usize,
) -> Iceoryx2Service {
    Iceoryx2Service::PublishSubscribe {
        history,
        buffer,
        safe_overflow,
        max_subscribers,
        max_publishers,
        max_nodes,
    }
}

const fn zkey(
    congestion_control: &'static str,
    priority: &'static str,
    express: bool,
    note: &'static str,
) -> Option<ZenohKey> {
    Some(ZenohKey {
        reliability: "reliable",
        congestion_control,
        priority,
        express,
        note,
    })
}

/// `…/events` (publish-subscribe): [`ContourEvent`].
pub const EVENTS_SERVICE: ServiceSpec = ServiceSpec {
    kind: "events",
    name: "{prefix}/{instrument}/events",
    payload: Some(ContourEvent::TYPE_NAME),
    direction: "acquisition publishes, sorter subscribes",
    client: "publish one ContourEvent per vesicle; with iceoryx2 notify events_notify after each send (an event-driven sorter sleeps until notified)",
    iceoryx2: pubsub(0, 128, true, 4, 4, 20),
    zenoh: zkey("block", "data", false, "a replay blocks; live acquisition may use drop; the payload is the whole struct or only its first 40 + 4 * n_points bytes"),
};
/// `…/events` (event service): the wake-up of an event-driven sorter.
pub const EVENTS_NOTIFY_SERVICE: ServiceSpec = ServiceSpec {
    kind: "events_notify",
    name: "{prefix}/{instrument}/events",
    payload: None,
    direction: "acquisition notifies, sorter listens",
    client: "iceoryx2 only: open the event service of the same name as the events service and notify after every event or measurement sent; a sorter with transport.wait = \"event\" sleeps until notified (without notifications it sees events only after its next timeout, ~20 ms)",
    iceoryx2: Iceoryx2Service::Event { max_notifiers: 16, max_listeners: 16, max_nodes: 36, event_id_max_value: 255, notify_event_id: 0 },
    zenoh: None,
};
/// `…/measurements`: [`MeasurementInfo`].
pub const MEASUREMENTS_SERVICE: ServiceSpec = ServiceSpec {
    kind: "measurements",
    name: "{prefix}/{instrument}/measurements",
    payload: Some(MeasurementInfo::TYPE_NAME),
    direction: "acquisition publishes, sorter subscribes",
    client: "publish before the first event of a measurement and on every change (see the measurement contract)",
    iceoryx2: pubsub(1, 4, true, 8, 4, 20),
    zenoh: zkey("block", "data_high", false, "zenoh keeps nothing for late joiners: publish again when a sorter appears"),
};
/// `…/measurement_status`: [`MeasurementStatus`].
pub const STATUS_SERVICE: ServiceSpec = ServiceSpec {
    kind: "measurement_status",
    name: "{prefix}/{instrument}/measurement_status",
    payload: Some(MeasurementStatus::TYPE_NAME),
    direction: "sorter publishes, acquisition subscribes",
    client: "subscribe before publishing the MeasurementInfo; one MeasurementStatus answers each MeasurementInfo received",
    iceoryx2: pubsub(4, 8, true, 8, 2, 20),
    zenoh: zkey("block", "data_high", false, "sent once per MeasurementInfo received"),
};
/// `…/decisions`: [`SortDecision`].
pub const DECISIONS_SERVICE: ServiceSpec = ServiceSpec {
    kind: "decisions",
    name: "{prefix}/{instrument}/decisions",
    payload: Some(SortDecision::TYPE_NAME),
    direction: "sorter publishes, gate subscribes",
    client: "subscribe before the events start; a slow gate loses its own copies (iceoryx2: counted as RECEIVER_FULL), never blocks the sorter",
    iceoryx2: pubsub(0, 1024, false, 8, 2, 20),
    zenoh: zkey("drop", "real_time", false, "drop by default (zenoh.block_when_congested = true: block, for replays); batched, so a stalled link holds up to 16 batches of decisions before anything is dropped"),
};
/// `…/population`: [`PopulationReport`].
pub const POPULATION_SERVICE: ServiceSpec = ServiceSpec {
    kind: "population",
    name: "{prefix}/{instrument}/population",
    payload: Some(PopulationReport::TYPE_NAME),
    direction: "sorter publishes, monitor subscribes",
    client: "subscribe any time; iceoryx2 keeps the last report for late subscribers",
    iceoryx2: pubsub(1, 8, true, 8, 2, 20),
    zenoh: zkey("drop", "data", false, "the next report replaces a lost one"),
};

/// `…/triggers`: [`GateTrigger`].
pub const TRIGGERS_SERVICE: ServiceSpec = ServiceSpec {
    kind: "triggers",
    name: "{prefix}/{instrument}/triggers",
    payload: Some(GateTrigger::TYPE_NAME),
    direction: "gate publishes, DAQ / FPGA subscribes",
    client: "zenoh or iceoryx2 (the gate's [gate.triggers]): subscribe any time; one GateTrigger per fired pulse, sent when the gate fires it (the pulse itself is the gate's output; this is its record for a box that acts on it or logs it)",
    iceoryx2: pubsub(0, 1024, false, 8, 2, 20),
    zenoh: zkey("drop", "real_time", true, "express: sent at once, not batched; a congested link drops (the gate never waits)"),
};

/// The default service prefix: names are `<prefix>/<instrument>/<service>`.
pub const DEFAULT_PREFIX: &str = "guvsort";

/// Every service (iceoryx2) and key expression (zenoh) of an instrument, with the
/// settings a client must use.
pub const SERVICES: &[ServiceSpec] = &[
    EVENTS_SERVICE,
    EVENTS_NOTIFY_SERVICE,
    MEASUREMENTS_SERVICE,
    STATUS_SERVICE,
    DECISIONS_SERVICE,
    POPULATION_SERVICE,
    TRIGGERS_SERVICE,
];

#[cfg(test)]
mod tests;
