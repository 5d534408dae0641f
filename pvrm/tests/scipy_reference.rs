//! The offline filters, the differentiation and the sEMG chain against SciPy/NumPy on the
//! committed fixture `pvrm/tests/fixtures/scipy_reference.json`, written by
//! `tests/reference/pvrm_reference.py`: every sample to 1e-9.

use serde_json::Value;

const FIXTURE: &str = include_str!("fixtures/scipy_reference.json");
const TOL: f64 = 1e-9;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("an array")
        .iter()
        .map(|x| x.as_f64().expect("a number"))
        .collect()
}

/// The largest absolute difference, after checking the lengths agree.
fn check(name: &str, ours: &[f64], scipy: &[f64]) -> f64 {
    assert_eq!(ours.len(), scipy.len(), "{name}: length");
    let worst = ours
        .iter()
        .zip(scipy)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let scale = scipy.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        worst <= TOL,
        "{name}: worst difference {worst:e} exceeds {TOL:e}"
    );
    println!("{name}: worst difference {worst:.3e} (largest value {scale:.3})");
    worst
}

#[test]
fn butterworth_sosfiltfilt_matches_scipy() {
    let f: Value = serde_json::from_str(FIXTURE).unwrap();
    let cases = f["lowpass"].as_array().unwrap();
    assert_eq!(cases.len(), 3);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let sos = pvrm::butter_lowpass(
            4,
            c["cutoff_hz"].as_f64().unwrap(),
            c["fs_hz"].as_f64().unwrap(),
        )
        .unwrap();
        // The same cascade: SciPy's pad length and the overall DC gain.
        let scipy_sos = c["sos"].as_array().unwrap();
        assert_eq!(sos.sections.len(), scipy_sos.len(), "{name}");
        let gain = |secs: Vec<([f64; 3], [f64; 3])>| {
            secs.iter()
                .map(|(b, a)| b.iter().sum::<f64>() / a.iter().sum::<f64>())
                .product::<f64>()
        };
        let ours_dc = gain(sos.sections.iter().map(|s| (s.b, s.a)).collect());
        let scipy_dc = gain(
            scipy_sos
                .iter()
                .map(|r| {
                    let r = floats(r);
                    ([r[0], r[1], r[2]], [r[3], r[4], r[5]])
                })
                .collect(),
        );
        assert!((ours_dc - scipy_dc).abs() < 1e-12, "{name}: DC gain");
        let y = sos.filtfilt(&floats(&c["x"])).unwrap();
        check(name, &y, &floats(&c["y"]));
    }
}

#[test]
fn gradient_matches_numpy() {
    let f: Value = serde_json::from_str(FIXTURE).unwrap();
    for c in f["gradient"].as_array().unwrap() {
        let y = pvrm::gradient(&floats(&c["x"]), c["dt_s"].as_f64().unwrap());
        check(c["name"].as_str().unwrap(), &y, &floats(&c["y"]));
    }
}

#[test]
fn emg_chain_matches_scipy_step_by_step() {
    let f: Value = serde_json::from_str(FIXTURE).unwrap();
    let e = &f["emg"];
    let fs = e["fs_hz"].as_f64().unwrap();
    let x = floats(&e["x"]);
    let d = pvrm::detrend_linear(&x);
    check("detrend", &d, &floats(&e["detrended"]));
    let notch = pvrm::iirnotch(50.0, 30.0, fs).unwrap();
    let s = notch.sections[0];
    for (i, (ours, theirs)) in
        s.b.iter()
            .chain(&s.a)
            .zip(floats(&e["notch_b"]).iter().chain(&floats(&e["notch_a"])))
            .enumerate()
    {
        assert!((ours - theirs).abs() < 1e-15, "iirnotch coefficient {i}");
    }
    let n = notch.filtfilt(&d).unwrap();
    check("notch filtfilt", &n, &floats(&e["notched"]));
    let bp = pvrm::butter_bandpass(4, 10.0, 500.0, fs).unwrap();
    let band = bp.filtfilt(&n).unwrap();
    check("band-pass sosfiltfilt", &band, &floats(&e["band"]));
    let rect: Vec<f64> = band.iter().map(|v| v.abs()).collect();
    check("rectified", &rect, &floats(&e["rectified"]));
    let w = e["envelope_window"].as_u64().unwrap() as usize;
    let env = pvrm::moving_mean(&rect, w);
    check("envelope", &env, &floats(&e["envelope"]));
    // The chain as the analysis runs it, end to end.
    let (r2, env2) = pvrm::emg_envelope_chain(&x).unwrap();
    check("chain: rectified", &r2, &floats(&e["rectified"]));
    check("chain: envelope", &env2, &floats(&e["envelope"]));
}

/// The same Butterworth design as the gateway's causal `dsp::Butterworth4` (Tustin with
/// pre-warping): run forward from rest, the two agree sample by sample.
#[test]
fn the_causal_design_is_the_gateways() {
    let dt = 1e-3;
    let sos = pvrm::butter_lowpass(4, 20.0, 1.0 / dt).unwrap();
    let mut gw = dsp::Butterworth4::new(20.0, dt);
    let x: Vec<f64> = (0..3000)
        .map(|i| {
            let t = i as f64 * dt;
            (2.0 * std::f64::consts::PI * 7.0 * t).sin() + if t > 1.0 { 2.0 } else { 0.0 }
        })
        .collect();
    let ours = sos.filter(&x);
    let theirs: Vec<f64> = x.iter().map(|v| gw.step(*v)).collect();
    check("causal Butterworth vs dsp::Butterworth4", &ours, &theirs);
}
