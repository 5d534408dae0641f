//! Bad input is refused with an error that names the file and, where there is one, the line;
//! nothing is returned (a server stores nothing).

use pvrm::synth::{self, SynthConfig};
use pvrm::{Dataset, InputError, InputErrorKind, Limits};

/// One small synthetic subject, as files.
fn files() -> Vec<(String, Vec<u8>)> {
    let cfg = SynthConfig {
        subjects_per_level: 1,
        mas_levels: vec![2],
        fast_per_muscle: 1,
        slow_cycles: 0,
        ..SynthConfig::default()
    };
    synth::cohort(&cfg).files
}

fn text(files: &[(String, Vec<u8>)], path: &str) -> String {
    let f = files.iter().find(|f| f.0 == path).expect(path);
    String::from_utf8(f.1.clone()).unwrap()
}

fn with(mut files: Vec<(String, Vec<u8>)>, path: &str, body: String) -> Vec<(String, Vec<u8>)> {
    files.iter_mut().find(|f| f.0 == path).expect(path).1 = body.into_bytes();
    files
}

/// Replaces data line `line` (1-based, the header is line 1) by `f(line)`.
fn edit_line(body: &str, line: usize, f: impl Fn(&str) -> String) -> String {
    body.lines()
        .enumerate()
        .map(|(i, l)| if i + 1 == line { f(l) } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

fn refused(files: Vec<(String, Vec<u8>)>, limits: &Limits) -> InputError {
    match Dataset::from_files(files, limits) {
        Ok(_) => panic!("the dataset should have been refused"),
        Err(e) => e,
    }
}

/// The one place the tests check a refusal: file, line, kind, and that the message says both.
fn check(e: &InputError, file: &str, line: Option<usize>, kind: fn(&InputErrorKind) -> bool) {
    assert_eq!(e.file, file, "{e}");
    assert_eq!(e.line, line, "{e}");
    assert!(kind(&e.kind), "unexpected kind: {e}");
    let msg = e.to_string();
    assert!(msg.starts_with(file), "{msg}");
    if let Some(l) = line {
        assert!(msg.contains(&format!("{file}:{l}:")), "{msg}");
    }
}

const FT: &str = "S001/fast-biceps-1/ft.csv";
const IMU: &str = "S001/fast-biceps-1/imu_forearm.csv";
const EMG: &str = "S001/fast-biceps-1/emg.csv";
const SUBJECT: &str = "S001/subject.toml";

#[test]
fn the_unedited_subject_parses() {
    let ds = Dataset::from_files(files(), &Limits::default()).unwrap();
    assert_eq!(ds.subjects.len(), 1);
    assert_eq!(ds.subjects[0].trials.len(), 8);
    assert_eq!(ds.sha256.len(), 64);
}

#[test]
fn a_stream_with_a_gap() {
    let f = files();
    // Drop data rows 100–109 of the IMU (10 samples, 0.1 s): the row after the gap is named.
    let body: String = text(&f, IMU)
        .lines()
        .enumerate()
        .filter(|(i, _)| !(100..110).contains(i))
        .map(|(_, l)| format!("{l}\n"))
        .collect();
    let e = refused(with(f, IMU, body), &Limits::default());
    check(&e, IMU, Some(101), |k| {
        matches!(k, InputErrorKind::Gap { .. })
    });
}

#[test]
fn a_truncated_csv() {
    let f = files();
    let body = text(&f, FT);
    // Cut the file in the middle of its 500th line.
    let cut: usize = body.lines().take(499).map(|l| l.len() + 1).sum::<usize>() + 10;
    let e = refused(with(f, FT, body[..cut].to_string()), &Limits::default());
    check(&e, FT, Some(500), |k| {
        matches!(k, InputErrorKind::FieldCount { .. })
    });
}

#[test]
fn a_time_base_going_backwards() {
    let f = files();
    let body = edit_line(&text(&f, EMG), 1000, |l| {
        let (_, rest) = l.split_once(',').unwrap();
        format!("0.0,{rest}")
    });
    let e = refused(with(f, EMG, body), &Limits::default());
    check(&e, EMG, Some(1000), |k| {
        matches!(k, InputErrorKind::TimeBackwards { .. })
    });
}

#[test]
fn a_subject_file_with_a_missing_field() {
    let f = files();
    let body: String = text(&f, SUBJECT)
        .lines()
        .filter(|l| !l.starts_with("body_mass_kg"))
        .map(|l| format!("{l}\n"))
        .collect();
    let e = refused(with(f, SUBJECT, body), &Limits::default());
    check(
        &e,
        SUBJECT,
        Some(1),
        |k| matches!(k, InputErrorKind::Toml(m) if m.contains("body_mass_kg")),
    );
}

#[test]
fn a_subject_value_out_of_range_names_its_line() {
    let f = files();
    let body = text(&f, SUBJECT);
    let line = body.lines().position(|l| l.starts_with("lf_m")).unwrap() + 1;
    let body = edit_line(&body, line, |_| "lf_m = 7.0".into());
    let e = refused(with(f, SUBJECT, body), &Limits::default());
    check(
        &e,
        SUBJECT,
        Some(line),
        |k| matches!(k, InputErrorKind::Field { field, .. } if field == "lf_m"),
    );
}

#[test]
fn a_number_that_is_not_one_and_a_missing_file() {
    let f = files();
    let body = edit_line(&text(&f, FT), 7, |l| {
        let mut parts: Vec<&str> = l.split(',').collect();
        parts[3] = "1e999";
        parts.join(",")
    });
    let e = refused(with(f.clone(), FT, body), &Limits::default());
    check(
        &e,
        FT,
        Some(7),
        |k| matches!(k, InputErrorKind::BadNumber { column, .. } if column == "fz_n"),
    );
    let missing: Vec<_> = f.into_iter().filter(|x| x.0 != FT).collect();
    let e = refused(missing, &Limits::default());
    check(&e, FT, None, |k| matches!(k, InputErrorKind::Missing));
}

#[test]
fn inputs_past_the_limits() {
    let f = files();
    let largest = f.iter().map(|x| x.1.len()).max().unwrap() as u64;
    let e = refused(
        f.clone(),
        &Limits {
            max_file_bytes: largest - 1,
            ..Limits::default()
        },
    );
    assert!(matches!(e.kind, InputErrorKind::TooLarge { .. }), "{e}");
    let total: u64 = f.iter().map(|x| x.1.len() as u64).sum();
    let e = refused(
        f.clone(),
        &Limits {
            max_total_bytes: total - 1,
            ..Limits::default()
        },
    );
    assert!(matches!(e.kind, InputErrorKind::Dataset(_)), "{e}");
    let e = refused(
        f,
        &Limits {
            max_rows: 1000,
            ..Limits::default()
        },
    );
    assert_eq!(e.line, Some(1002), "{e}");
    assert!(
        matches!(e.kind, InputErrorKind::TooManyRows { limit: 1000 }),
        "{e}"
    );
}

#[test]
fn not_a_dataset() {
    let e = refused(
        vec![("README.md".to_string(), b"hello".to_vec())],
        &Limits::default(),
    );
    assert!(matches!(e.kind, InputErrorKind::NoSubjects), "{e}");
    let mut f = files();
    f.push(("S001/fast-quads-1/emg.csv".into(), b"t_s\n".to_vec()));
    let e = refused(f, &Limits::default());
    assert!(matches!(e.kind, InputErrorKind::UnknownTrial(_)), "{e}");
    let e = refused(
        vec![("S001/subject.toml".to_string(), vec![0xff, 0xfe, 0x00])],
        &Limits::default(),
    );
    check(&e, SUBJECT, None, |k| matches!(k, InputErrorKind::NotUtf8));
}
