//! Wire types of guvsort: the exact bytes that travel between acquisition, the sorter,
//! a sort gate and a monitor.
//!
//! Four message types cross process (and language) boundaries:
//!
//! | type | direction | when | iceoryx2 type name | size |
//! |---|---|---|---|---|
//! | [`MeasurementInfo`] | acquisition → sorter | once per measurement and on change | `guvsort.MeasurementInfo.v1` | 88 |
//! | [`ContourEvent`] | acquisition → sorter | per vesicle | `guvsort.ContourEvent.v1` | 16 424 |
//! | [`SortDecision`] | sorter → gate, recorder | exactly one per event | `guvsort.SortDecision.v1` | 72 |
//! | [`PopulationReport`] | sorter → monitor | every few hundred ms | `guvsort.PopulationReport.v1` | 928 |
//!
//! Nested element types: [`PointU16`] (`guvsort.PointU16.v1`, 4 bytes) and [`ClassStats`]
//! (`guvsort.ClassStats.v1`, 72 bytes).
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
//! (`guvsort.PointU16.v1` elements, header `guvsort.ContourHeader.v1`).
//!
//! # Clocks
//!
//! `ContourEvent::timestamp_ns` is the acquisition's clock (whatever the camera driver
//! provides), echoed unchanged as `SortDecision::acq_timestamp_ns`. `recv_ns` and
//! `send_ns` in [`SortDecision`] and `time_ns` in [`PopulationReport`] are the
//! sorter's `CLOCK_MONOTONIC` in nanoseconds: differences are latencies, absolute values
//! mean nothing across hosts or reboots.
//!
//! # Layout tables
//!
//! Offsets in bytes. `f64`/`f32` are IEEE 754, all little-endian.
//!
//! ## `MeasurementInfo` (88 bytes, align 8)
//!
//! | offset | field | type | unit | meaning |
//! |---|---|---|---|---|
//! | 0 | version | u16 | – | [`PROTO_VERSION`] |
//! | 2 | medium | u8 | – | [`MediumCode`]: 0 unknown, 1 CellCarrier 0.49 %, 2 CellCarrierB 0.59 %, 3 MC 0.83 %, 4 water |
//! | 3 | _pad0 | u8 | – | zero |
//! | 4 | measurement_id | u32 | – | identifies the measurement; events refer to it |
//! | 8 | pixel_size_um | f64 | µm/px | |
//! | 16 | flow_rate_ul_s | f64 | µL/s | total flow rate |
//! | 24 | channel_width_um | f64 | µm | |
//! | 32 | temperature_c | f64 | °C | NaN = unknown |
//! | 40 | viscosity_mpa_s | f64 | mPa·s | NaN = compute from medium |
//! | 48 | roi_width | u16 | px | |
//! | 50 | roi_height | u16 | px | |
//! | 52 | _pad1 | u32 | – | zero |
//! | 56 | instrument_id | [u8; 32] | – | ASCII, NUL-padded |
//!
//! ## `ContourEvent` (16 424 bytes, align 8)
//!
//! | offset | field | type | unit | meaning |
//! |---|---|---|---|---|
//! | 0 | version | u16 | – | [`PROTO_VERSION`] |
//! | 2 | flags | u16 | – | reserved, zero |
//! | 4 | measurement_id | u32 | – | the [`MeasurementInfo`] this event belongs to |
//! | 8 | event_index | u64 | – | contiguous per measurement, from 0 |
//! | 16 | timestamp_ns | u64 | ns | acquisition clock |
//! | 24 | frame | u64 | – | camera frame number |
//! | 32 | n_points | u32 | – | used entries of `points`, ≤ [`MAX_POINTS`] |
//! | 36 | _pad0 | u32 | – | zero |
//! | 40 | points | [PointU16; 4096] | px | contour, `x` then `y` (u16 each) per point |
//!
//! ## `SortDecision` (72 bytes, align 8)
//!
//! | offset | field | type | unit | meaning |
//! |---|---|---|---|---|
//! | 0 | version | u16 | – | [`PROTO_VERSION`] |
//! | 2 | verdict | u8 | – | [`Verdict`]: 0 no-sort, 1 sort, 2 reject |
//! | 3 | class | i8 | – | population class, −1 none |
//! | 4 | measurement_id | u32 | – | echoed |
//! | 8 | event_index | u64 | – | echoed |
//! | 16 | reason | u16 | – | [`ReasonCode`] |
//! | 18 | _pad0 | u16 | – | zero |
//! | 20 | flags | u32 | – | [`decision_flags`]: which of the numbers below are present |
//! | 24 | posterior | f32 | – | posterior probability of `class`, 0..1 |
//! | 28 | deform_corrected | f32 | – | deformation after pixelation correction |
//! | 32 | ln_k | f64 | ln(N/m) | ln of K from the direct law |
//! | 40 | area_um | f32 | µm² | convex-hull area |
//! | 44 | _pad1 | u32 | – | zero |
//! | 48 | recv_ns | u64 | ns | sorter CLOCK_MONOTONIC at receipt |
//! | 56 | send_ns | u64 | ns | sorter CLOCK_MONOTONIC just before send |
//! | 64 | acq_timestamp_ns | u64 | ns | `ContourEvent::timestamp_ns`, echoed |
//!
//! ## `ClassStats` (72 bytes, align 8)
//!
//! | offset | field | type | unit | meaning |
//! |---|---|---|---|---|
//! | 0 | flags | u32 | – | [`class_flags`] |
//! | 4 | _pad0 | u32 | – | zero |
//! | 8 | n | u64 | – | events assigned to the class |
//! | 16 | weight | f64 | – | mixture weight |
//! | 24 | lnk_mean | f64 | ln(N/m) | mean of ln K |
//! | 32 | lnk_sd | f64 | ln(N/m) | standard deviation of ln K |
//! | 40 | k_running | f64 | N/m | running estimate of K |
//! | 48 | k_ci_lo | f64 | N/m | lower confidence limit (0.0 + flag when unbounded) |
//! | 56 | k_ci_hi | f64 | N/m | upper confidence limit (0.0 + flag when unbounded) |
//! | 64 | k_direct_median | f64 | N/m | median of per-event direct K |
//!
//! ## `PopulationReport` (928 bytes, align 8)
//!
//! | offset | field | type | unit | meaning |
//! |---|---|---|---|---|
//! | 0 | version | u16 | – | [`PROTO_VERSION`] |
//! | 2 | n_classes | u8 | – | valid entries of `classes`, ≤ [`MAX_CLASSES`] |
//! | 3 | _pad0 | u8 | – | zero |
//! | 4 | measurement_id | u32 | – | |
//! | 8 | report_index | u64 | – | counts reports from 0 |
//! | 16 | time_ns | u64 | ns | sorter CLOCK_MONOTONIC |
//! | 24 | events_in | u64 | – | events received |
//! | 32 | decisions | [u64; 32] | – | decisions per [`ReasonCode`], indexed by code |
//! | 288 | drops | [u64; 8] | – | drops per [`DropReason`], indexed by code |
//! | 352 | classes | [ClassStats; 8] | – | per class |
#![forbid(unsafe_op_in_unsafe_fn)]

use core::mem::{align_of, offset_of, size_of};
use serde::{Deserialize, Serialize};

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;

/// Version of the wire layout; the first field of every message.
pub const PROTO_VERSION: u16 = 1;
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
        $name:ident : $repr:ty { $( $(#[$vmeta:meta])* $var:ident = $val:expr ),+ $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[repr($repr)]
        pub enum $name { $( $(#[$vmeta])* $var = $val ),+ }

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
        /// Target population, confident: sorted.
        SORT = 0,
        /// Confidently assigned to a non-target population.
        NOT_TARGET = 1,
        /// Posterior below the threshold.
        LOW_CONFIDENCE = 2,
        /// Mixture not yet warmed up; no decision possible.
        WARMUP = 3,
        /// Porosity (area ratio) out of range: not a clean vesicle.
        REJECT_POROSITY = 4,
        /// Area out of range.
        REJECT_AREA = 5,
        /// Deformation out of range.
        REJECT_DEFORM = 6,
        /// Contour unusable (too few points, collinear, zero area, or a point outside the
        /// ROI declared in `MeasurementInfo`).
        REJECT_CONTOUR = 7,
        /// Outside the validity range of the K law.
        OUTSIDE_LAW_RANGE = 8,
        /// Too stiff to resolve: K is only a lower bound.
        STIFF_CENSORED = 9,
        /// Event refers to a measurement the sorter has no [`MeasurementInfo`] for.
        UNKNOWN_MEASUREMENT = 10,
        /// Decision would be late for the gate.
        DEADLINE = 11,
        /// `n_points` > [`MAX_POINTS`].
        REJECT_TOO_MANY_POINTS = 12,
        /// Payload version is not [`PROTO_VERSION`].
        REJECT_VERSION = 13,
        /// An event with this index was already decided.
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
        /// A bounded queue between transport and hot loop was full.
        QUEUE_FULL = 0,
        /// The transport failed to deliver or receive.
        TRANSPORT_ERROR = 1,
        /// Discarded during shutdown.
        SHUTDOWN = 2,
        /// A gap in `event_index`: events lost before they reached the sorter.
        SEQUENCE_GAP = 3,
        /// Bytes of the wrong length or version.
        MALFORMED = 4,
        /// A slow receiver's buffer was full; its copy was discarded.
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
        /// Not a valid vesicle event.
        Reject = 2,
    }
}

code_enum! {
    /// [`MeasurementInfo::medium`].
    MediumCode: u8 {
        /// Not known; the viscosity must then be given.
        Unknown = 0,
        /// CellCarrier, 0.49 % methyl cellulose.
        CellCarrier = 1,
        /// CellCarrierB, 0.59 % methyl cellulose.
        CellCarrierB = 2,
        /// 0.83 % methyl cellulose.
        Mc083 = 3,
        /// Water.
        Water = 4,
    }
}

const _: () = assert!(ReasonCode::COUNT <= MAX_REASONS);
const _: () = assert!(DropReason::COUNT <= MAX_DROP_REASONS);

/// Bits of [`SortDecision::flags`]: a number is meaningful only if its bit is set;
/// otherwise it is `0.0` on the wire.
pub mod decision_flags {
    /// `ln_k` holds a value.
    pub const HAS_LN_K: u32 = 1 << 0;
    /// `deform_corrected` holds a value.
    pub const HAS_DEFORM: u32 = 1 << 1;
    /// `area_um` holds a value.
    pub const HAS_AREA: u32 = 1 << 2;
    /// `posterior` holds a value.
    pub const HAS_POSTERIOR: u32 = 1 << 3;
}

/// Bits of [`ClassStats::flags`].
pub mod class_flags {
    /// The class entry is filled in.
    pub const VALID: u32 = 1 << 0;
    /// `k_ci_lo` is unbounded (written as 0.0).
    pub const CI_LO_UNBOUNDED: u32 = 1 << 1;
    /// `k_ci_hi` is unbounded (written as 0.0).
    pub const CI_HI_UNBOUNDED: u32 = 1 << 2;
    /// No direct-law median yet (written as 0.0).
    pub const NO_DIRECT_MEDIAN: u32 = 1 << 3;
    /// No running K yet (too few events, or a non-positive D(A) slope; written as 0.0).
    pub const NO_K_RUNNING: u32 = 1 << 4;
}

// ---------------------------------------------------------------------------------------
// Types
// ---------------------------------------------------------------------------------------

/// One contour point, pixel coordinates in the ROI.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.PointU16.v1")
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
    type_name("guvsort.MeasurementInfo.v1")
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
    type_name("guvsort.ContourEvent.v1")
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
    type_name("guvsort.SortDecision.v1")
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
    type_name("guvsort.ClassStats.v1")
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

/// Running state of the populations and the sorter's counters.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("guvsort.PopulationReport.v1")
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
}

// Sizes and alignments are part of the protocol (Python mirrors them).
const _: () = assert!(size_of::<PointU16>() == 4 && align_of::<PointU16>() == 2);
const _: () = assert!(size_of::<MeasurementInfo>() == 88 && align_of::<MeasurementInfo>() == 8);
const _: () = assert!(size_of::<ContourEvent>() == 16_424 && align_of::<ContourEvent>() == 8);
const _: () = assert!(size_of::<SortDecision>() == 72 && align_of::<SortDecision>() == 8);
const _: () = assert!(size_of::<ClassStats>() == 72 && align_of::<ClassStats>() == 8);
const _: () = assert!(size_of::<PopulationReport>() == 928 && align_of::<PopulationReport>() == 8);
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

impl Wire for MeasurementInfo {
    const TYPE_NAME: &'static str = "guvsort.MeasurementInfo.v1";
    fn version(&self) -> u16 {
        self.version
    }
}

impl Wire for ContourEvent {
    const TYPE_NAME: &'static str = "guvsort.ContourEvent.v1";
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
    const TYPE_NAME: &'static str = "guvsort.SortDecision.v1";
    fn version(&self) -> u16 {
        self.version
    }
}

impl Wire for PopulationReport {
    const TYPE_NAME: &'static str = "guvsort.PopulationReport.v1";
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
    /// Fields in offset order.
    pub fields: Vec<FieldLayout>,
}

fn field_size<T, F>(_: fn(&T) -> &F) -> usize {
    size_of::<F>()
}

macro_rules! layout {
    ($t:ty, $tn:expr, [ $( ($f:ident, $ty:expr, $unit:expr) ),+ $(,)? ]) => {
        TypeLayout {
            name: stringify!($t),
            type_name: $tn,
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![ $( FieldLayout {
                name: stringify!($f),
                offset: offset_of!($t, $f),
                size: field_size::<$t, _>(|v| &v.$f),
                ty: $ty,
                unit: $unit,
            } ),+ ],
        }
    };
}

/// Layouts of all wire types (including the nested [`PointU16`] and [`ClassStats`]),
/// computed from the type definitions, for `guvsort proto --layout --json` and for
/// writing a matching Python ctypes Structure.
pub fn layouts() -> Vec<TypeLayout> {
    vec![
        layout!(
            PointU16,
            "guvsort.PointU16.v1",
            [(x, "u16", "px"), (y, "u16", "px")]
        ),
        layout!(
            MeasurementInfo,
            MeasurementInfo::TYPE_NAME,
            [
                (version, "u16", "-"),
                (medium, "u8", "-"),
                (_pad0, "u8", "-"),
                (measurement_id, "u32", "-"),
                (pixel_size_um, "f64", "um/px"),
                (flow_rate_ul_s, "f64", "uL/s"),
                (channel_width_um, "f64", "um"),
                (temperature_c, "f64", "degC"),
                (viscosity_mpa_s, "f64", "mPa*s"),
                (roi_width, "u16", "px"),
                (roi_height, "u16", "px"),
                (_pad1, "u32", "-"),
                (instrument_id, "[u8; 32]", "-"),
            ]
        ),
        layout!(
            ContourEvent,
            ContourEvent::TYPE_NAME,
            [
                (version, "u16", "-"),
                (flags, "u16", "-"),
                (measurement_id, "u32", "-"),
                (event_index, "u64", "-"),
                (timestamp_ns, "u64", "ns"),
                (frame, "u64", "-"),
                (n_points, "u32", "-"),
                (_pad0, "u32", "-"),
                (points, "[PointU16; 4096]", "px"),
            ]
        ),
        layout!(
            SortDecision,
            SortDecision::TYPE_NAME,
            [
                (version, "u16", "-"),
                (verdict, "u8", "-"),
                (class, "i8", "-"),
                (measurement_id, "u32", "-"),
                (event_index, "u64", "-"),
                (reason, "u16", "-"),
                (_pad0, "u16", "-"),
                (flags, "u32", "-"),
                (posterior, "f32", "-"),
                (deform_corrected, "f32", "-"),
                (ln_k, "f64", "ln(N/m)"),
                (area_um, "f32", "um^2"),
                (_pad1, "u32", "-"),
                (recv_ns, "u64", "ns"),
                (send_ns, "u64", "ns"),
                (acq_timestamp_ns, "u64", "ns"),
            ]
        ),
        layout!(
            ClassStats,
            "guvsort.ClassStats.v1",
            [
                (flags, "u32", "-"),
                (_pad0, "u32", "-"),
                (n, "u64", "-"),
                (weight, "f64", "-"),
                (lnk_mean, "f64", "ln(N/m)"),
                (lnk_sd, "f64", "ln(N/m)"),
                (k_running, "f64", "N/m"),
                (k_ci_lo, "f64", "N/m"),
                (k_ci_hi, "f64", "N/m"),
                (k_direct_median, "f64", "N/m"),
            ]
        ),
        layout!(
            PopulationReport,
            PopulationReport::TYPE_NAME,
            [
                (version, "u16", "-"),
                (n_classes, "u8", "-"),
                (_pad0, "u8", "-"),
                (measurement_id, "u32", "-"),
                (report_index, "u64", "-"),
                (time_ns, "u64", "ns"),
                (events_in, "u64", "-"),
                (decisions, "[u64; 32]", "-"),
                (drops, "[u64; 8]", "-"),
                (classes, "[ClassStats; 8]", "-"),
            ]
        ),
    ]
}

#[cfg(test)]
mod tests;
