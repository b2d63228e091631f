//! A function compiled twice, for any x86-64 CPU and for one with AVX2, and the build
//! chosen at run time (`avx2_dispatch!`).
//!
//! The release build targets baseline x86-64 (SSE2), where the compiler vectorises
//! loops two `f64` wide and cannot use a signed 32-bit min/max or a 32×32→64-bit
//! signed multiply in vector registers. The E-step of the deconvolved mixture
//! ([`crate::mixture::deconv`]) is compiled a second time with AVX2 enabled, and the
//! dispatcher calls that build when the CPU has it (a cached feature test). Neither
//! build fuses or reorders floating-point operations, so both give the same bits
//! (tests `avx2_sums_are_the_generic_ones`, `posteriors_lanes_are_the_scalar_ones`).
//! Elsewhere than on x86-64 only the generic build exists.
//!
//! Where the compiler does not vectorise the loop well even for AVX2 (interleaved
//! `i32` pairs: the contour's box and shoelace sum, [`crate::geometry::extent`]; the
//! hull's column filter; an event's `u16` points widened, [`crate::wire::widen_points`])
//! the AVX2 build is written with intrinsics beside the generic one, the same
//! run-time test picks it, and a property test holds it to the generic one's results.

/// `$name`: the function body, as `$generic` (`#[inline(always)]`), compiled a second
/// time as `$avx` with AVX2 enabled, and chosen at run time when the CPU has it (module
/// docs). Functions the body calls are in that build only where they are inlined
/// (`#[inline(always)]`).
macro_rules! avx2_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident / $avx:ident / $generic:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2, the only feature `$avx` is compiled for.
                return unsafe { $avx($($arg),*) };
            }
            $generic($($arg),*)
        }

        /// The AVX2 build (see `avx2_dispatch!`).
        ///
        /// # Safety
        /// The CPU must support AVX2.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx($($arg: $ty),*) -> $ret {
            $generic($($arg),*)
        }

        /// The function for any CPU (see `avx2_dispatch!`).
        #[inline(always)]
        fn $generic($($arg: $ty),*) -> $ret $body
    };
}

pub(crate) use avx2_dispatch;
