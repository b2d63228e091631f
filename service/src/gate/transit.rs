//! From the imaging region to the actuator: the vesicle's speed in the channel and the
//! transit delay, pure functions.
//!
//! Pressure-driven (Poiseuille) flow in a rectangular duct of width `w` and height `h`
//! has the series solution (Bruus, *Theoretical Microfluidics*, OUP 2008, §4.2.4; White,
//! *Viscous Fluid Flow*, 3rd ed., eq. 3-48), with the pressure gradient `G` and the
//! viscosity `η` (both cancel in the ratio below), `y` across the width from the centre
//! and `z` across the height from a wall:
//!
//! ```text
//! u(y, z) = 4 h² G / (π³ η) · Σ_{n odd} 1/n³ · [1 − cosh(nπ y / h) / cosh(nπ w / 2h)] · sin(nπ z / h)
//! Q       = h³ w G / (12 η) · [1 − 192 h / (π⁵ w) · Σ_{n odd} tanh(nπ w / 2h) / n⁵]
//! ```
//!
//! so the centre-line speed over the mean speed `Q / (w h)` is
//! [`centre_line_factor`]`(w, h)`: 2.0962 for a square channel (RT-DC's 20 × 20 and
//! 30 × 30 µm channels), 1.5 in the limit of wide parallel plates.
//!
//! A vesicle on the centre line moves with the fluid there only if it is small against
//! the channel; a vesicle that fills a good part of the cross-section lags behind
//! (it sees the slower fluid near the walls). The gate therefore takes the factor as a
//! setting (`gate.speed_factor`) whose default is the tracer's centre-line value, and
//! an instrument should calibrate it, or set `gate.delay_us` directly, from the measured
//! arrival of beads or vesicles at the actuator.

/// Centre-line over mean speed of Poiseuille flow in a `width` × `height` duct (any
/// unit, both positive): the series above, summed to 1e-12 relative.
pub fn centre_line_factor(width: f64, height: f64) -> f64 {
    let (w, h) = (width, height);
    let (mut s_max, mut s_q) = (0.0_f64, 0.0_f64);
    let pi = std::f64::consts::PI;
    let mut n = 1_u32;
    loop {
        let nf = f64::from(n);
        let arg = nf * pi * w / (2.0 * h);
        // 1 − 1/cosh(x) without overflow for large x.
        let one_minus_sech = if arg > 700.0 {
            1.0
        } else {
            1.0 - 1.0 / arg.cosh()
        };
        let sign = if (n / 2).is_multiple_of(2) { 1.0 } else { -1.0 };
        let t_max = sign * one_minus_sech / nf.powi(3);
        let t_q = arg.tanh() / nf.powi(5);
        s_max += t_max;
        s_q += t_q;
        if t_max.abs() < 1e-14 * s_max.abs() && n > 3 {
            break;
        }
        n += 2;
    }
    let u_max = 4.0 / pi.powi(3) * s_max;
    let u_mean = (1.0 - 192.0 * h / (pi.powi(5) * w) * s_q) / 12.0;
    u_max / u_mean
}

/// Mean speed of the flow, m/s, for a flow rate in µL/s and a channel in µm.
pub fn mean_speed_m_s(flow_rate_ul_s: f64, width_um: f64, height_um: f64) -> f64 {
    (flow_rate_ul_s * 1e-9) / (width_um * 1e-6 * height_um * 1e-6)
}

/// Transit time, ns, over `distance_um` at `speed_m_s`.
pub fn transit_ns(distance_um: f64, speed_m_s: f64) -> f64 {
    distance_um * 1e-6 / speed_m_s * 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_channel_centre_line_is_2_096_times_the_mean() {
        // Tabulated: u_max / u_mean = 2.0962 for a square duct (Shah & London, "Laminar
        // flow forced convection in ducts", 1978, table for aspect ratio 1).
        let f = centre_line_factor(20.0, 20.0);
        assert!((f - 2.0962).abs() < 5e-4, "{f}");
        // Independent of the unit and of which side is called the width.
        assert!((centre_line_factor(30.0, 30.0) - f).abs() < 1e-12);
        assert!((centre_line_factor(10.0, 40.0) - centre_line_factor(40.0, 10.0)).abs() < 1e-9);
    }

    #[test]
    fn wide_channel_tends_to_parallel_plates() {
        // Plane Poiseuille: u_max / u_mean = 3/2, approached as 1.5 (1 + 0.630 h/w):
        // the mean flow loses 192 ζ(5)·(31/32)/π⁵ · h/w = 0.630 h/w to the side walls.
        for w in [1000.0, 2000.0] {
            let f = centre_line_factor(w, 10.0);
            let want = 1.5 * (1.0 + 0.6302 * 10.0 / w);
            assert!((f - want).abs() < 5e-4, "{w}: {f} vs {want}");
        }
        // Shah & London: aspect ratio 0.5 → 1.9918 (u_max/u_mean).
        let f2 = centre_line_factor(20.0, 10.0);
        assert!((f2 - 1.9918).abs() < 2e-3, "{f2}");
    }

    #[test]
    fn transit_of_one_millimetre_at_rt_dc_flow() {
        // 0.04 µL/s through 20 × 20 µm: 0.1 m/s mean; 1 mm at 0.2096 m/s is 4.77 ms.
        let u = mean_speed_m_s(0.04, 20.0, 20.0);
        assert!((u - 0.1).abs() < 1e-12);
        let t = transit_ns(1000.0, u * centre_line_factor(20.0, 20.0));
        assert!((t - 4.7706e6).abs() < 2e3, "{t}");
    }
}
