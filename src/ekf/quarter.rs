//! Shared quarter-car pieces: the bounded slip and its partial derivatives.

/// Standard gravity (m/s²).
pub const G: f64 = 9.81;

/// Braking slip λ = (v − rω)/max(v, rω, v_ε) with ∂λ/∂ω and ∂λ/∂v on the active branch.
/// For ω, v ≥ 0 the result lies in [−1, 1]; it never divides by less than v_ε.
pub fn slip(omega: f64, v: f64, r: f64, v_eps: f64) -> (f64, f64, f64) {
    let rw = r * omega;
    let lam_num = v - rw;
    if v >= rw && v >= v_eps {
        // λ = 1 − rω/v
        (lam_num / v, -r / v, rw / (v * v))
    } else if rw > v && rw >= v_eps {
        // λ = v/(rω) − 1
        (lam_num / rw, -v / (rw * omega), 1.0 / rw)
    } else {
        (lam_num / v_eps, -r / v_eps, 1.0 / v_eps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slip_partials_match_finite_differences() {
        let r = 0.3;
        for &(w, v) in &[
            (70.0, 25.0),
            (90.0, 25.0),
            (1.0, 0.2),
            (0.0, 10.0),
            (2.0, 0.4),
        ] {
            let (l, lw, lv) = slip(w, v, r, 0.5);
            assert!((-1.0..=1.0).contains(&l));
            let e = 1e-7;
            let fw = (slip(w + e, v, r, 0.5).0 - slip(w - e, v, r, 0.5).0) / (2.0 * e);
            let fv = (slip(w, v + e, r, 0.5).0 - slip(w, v - e, r, 0.5).0) / (2.0 * e);
            assert!((fw - lw).abs() < 1e-5, "{w} {v}: {fw} vs {lw}");
            assert!((fv - lv).abs() < 1e-5, "{w} {v}: {fv} vs {lv}");
        }
        assert_eq!(slip(0.0, 0.0, r, 0.5).0, 0.0);
    }
}
