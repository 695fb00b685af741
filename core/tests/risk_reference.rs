//! The distortion risk measures against values computed independently: mpmath at 200 bits,
//! each value rounded once to the nearest double, so the file is the same bits on every CPU
//! (`scripts/risk-reference.py` wrote `tests/data/risk_reference.json`; `scripts/test.sh`
//! checks, bit for bit, that the file is what the script computes).
//!
//! The tolerances are the measured maxima rounded up (2026-12-15, x86-64; the M4 computes
//! the same f32 operations, `tests/tests/firmware_parity.rs` compares the decisions' bits).
//! Measured again against the mpmath file (issue 26: the earlier float64 reference of Pow
//! for eta < 0 cancelled, up to 3.5e-9 relative at tau = 1.5e-7): the same maxima to 1e-16,
//! none of them at a cancelling tau, so the bounds stand.

use eddy_core::{Distortion, GRID_TAUS, K, PAPER_TAUS, normal};
use serde_json::Value;

/// |beta - reference| for Wang, CPW and Pow, absolute (fractions are in (0, 1)).
/// Measured: Wang 3.9e-7 (Wang(-3) at 0.999: Phi^-1's 1e-7 relative error, times 3.1,
/// times Phi's slope), CPW 2.2e-7 (CPW(0.3) next to 1), Pow 5.8e-8.
const WANG_ABS: f64 = 5e-7;
const CPW_ABS: f64 = 3e-7;
const POW_ABS: f64 = 1e-7;
/// |Phi(x) - reference| absolute on x in [-10, 10], and relative where Phi(x) >= 1e-30.
/// Measured: 4.5e-8 and 4.8e-6 (at x = -10: the relative error grows as x^2 * 2^-24 in the lower
/// tail, from the rounding of x / sqrt(2)).
const CDF_ABS: f64 = 1e-7;
const CDF_REL: f64 = 6e-6;
/// |Phi^-1(p) - reference| relative, p in (0, 1) (AS 241's PPND7 promises about 1e-7 in
/// exact arithmetic; in f32 a few ulps more). Measured: 2.9e-7.
const PPF_REL: f64 = 5e-7;

fn reference() -> Value {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/risk_reference.json");
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).expect("risk_reference.json")
}

/// A JSON array of hexadecimal bit patterns.
fn hex(v: &Value) -> impl Iterator<Item = &str> {
    v.as_array().expect("array").iter().map(|h| h.as_str().expect("hex"))
}

fn f32s(v: &Value) -> Vec<f32> {
    hex(v).map(|h| f32::from_bits(u32::from_str_radix(h, 16).expect("f32 bits"))).collect()
}

fn f64s(v: &Value) -> Vec<f64> {
    hex(v).map(|h| f64::from_bits(u64::from_str_radix(h, 16).expect("f64 bits"))).collect()
}

fn f32_of(v: &Value) -> f32 {
    f32::from_bits(u32::from_str_radix(v.as_str().expect("hex"), 16).expect("f32 bits"))
}

#[test]
fn the_reference_covers_the_planners_fraction_sets_and_every_measure() {
    let doc = reference();
    let taus: Vec<u32> = f32s(&doc["taus"]).iter().map(|t| t.to_bits()).collect();
    for t in PAPER_TAUS.iter().chain(GRID_TAUS.iter()) {
        assert!(taus.contains(&t.to_bits()), "{t} is not in the reference");
    }
    for d in Distortion::ALL {
        let etas: Vec<f32> = doc["measures"]
            .as_array()
            .expect("measures")
            .iter()
            .filter(|m| m["measure"] == d.name())
            .map(|m| f32_of(&m["eta"]))
            .collect();
        let (low, high) = d.bounds();
        assert!(etas.len() >= 5, "{}: {etas:?}", d.name());
        assert!(etas.contains(&d.neutral()), "{}: the neutral parameter", d.name());
        if d != Distortion::Cvar {
            assert!(etas.contains(&low) && etas.contains(&high), "{}: both ends", d.name());
        }
    }
}

#[test]
fn every_measure_matches_the_reference() {
    let doc = reference();
    let taus = f32s(&doc["taus"]);
    let mut worst = std::collections::BTreeMap::new();
    for m in doc["measures"].as_array().expect("measures") {
        let d = Distortion::from_name(m["measure"].as_str().expect("name")).expect("a known measure");
        let eta = f32_of(&m["eta"]);
        assert!(d.accepts(eta), "{}({eta}) is in the reference but refused", d.name());
        let beta = f64s(&m["beta"]);
        assert_eq!(beta.len(), taus.len());
        for (&tau, &want) in taus.iter().zip(beta.iter()) {
            let got = d.apply(eta, tau);
            if d == Distortion::Cvar {
                // The authors' f32 product is the f64 product (exact) rounded once.
                assert_eq!(got.to_bits(), (want as f32).to_bits(), "cvar({eta}) at {tau}");
                continue;
            }
            let err = (f64::from(got) - want).abs();
            let w = worst.entry(d.name()).or_insert((0.0f64, 0.0f32, 0.0f32));
            if err > w.0 {
                *w = (err, eta, tau);
            }
        }
    }
    eprintln!("largest |beta - reference| (error, eta, tau): {worst:?}");
    for (name, bound) in [("wang", WANG_ABS), ("cpw", CPW_ABS), ("pow", POW_ABS)] {
        let (err, eta, tau) = worst[name];
        assert!(err <= bound, "{name}({eta}) at tau {tau}: |error| {err:e} > {bound:e}");
    }
}

#[test]
fn neutral_parameters_change_no_bit() {
    for d in Distortion::ALL {
        for taus in [PAPER_TAUS, GRID_TAUS] {
            let mut out = [0.0; K];
            d.apply_all(d.neutral(), &taus, &mut out);
            assert_eq!(out.map(f32::to_bits), taus.map(f32::to_bits), "{}", d.name());
        }
    }
}

#[test]
fn the_normal_cdf_and_its_inverse_match_the_reference() {
    let doc = reference();
    let (x, want) = (f32s(&doc["normal_cdf"]["x"]), f64s(&doc["normal_cdf"]["cdf"]));
    let (mut abs, mut rel) = (0.0f64, 0.0f64);
    for (&x, &w) in x.iter().zip(want.iter()) {
        let got = f64::from(normal::cdf(x));
        abs = abs.max((got - w).abs());
        if w >= 1e-30 {
            rel = rel.max((got - w).abs() / w);
        }
    }
    let (p, want) = (f32s(&doc["normal_ppf"]["p"]), f64s(&doc["normal_ppf"]["ppf"]));
    let mut ppf_rel = 0.0f64;
    for (&p, &w) in p.iter().zip(want.iter()) {
        let got = f64::from(normal::quantile(p));
        let err = if w == 0.0 { got.abs() } else { (got - w).abs() / w.abs() };
        ppf_rel = ppf_rel.max(err);
    }
    eprintln!("Phi: abs {abs:e}, rel {rel:e}; Phi^-1: rel {ppf_rel:e}");
    assert!(x.len() >= 2000 && p.len() >= 100);
    assert!(abs <= CDF_ABS, "Phi abs {abs:e}");
    assert!(rel <= CDF_REL, "Phi rel {rel:e}");
    assert!(ppf_rel <= PPF_REL, "Phi^-1 rel {ppf_rel:e}");
}
