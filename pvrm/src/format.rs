//! The recording format (documented in `pvrm/README.md`): a directory per subject holding
//! `subject.toml` and one directory per trial, each trial one CSV per stream with its own
//! time base. Parsed from in-memory `(relative path, bytes)` pairs, so a server can feed it
//! the entries of a zip without touching disk; [`Dataset::from_files`] validates everything
//! before anything is analysed, and every refusal names the file and, where there is one,
//! the line.

use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::fmt;

/// Bounds on what a dataset may hold, checked before and while parsing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub max_file_bytes: u64,
    pub max_total_bytes: u64,
    /// Data rows per CSV (1600 Hz for 20 min is 1.92 M).
    pub max_rows: usize,
    pub max_subjects: usize,
    pub max_trials_per_subject: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_file_bytes: 256 << 20,
            max_total_bytes: 8 << 30,
            max_rows: 2_000_000,
            max_subjects: 1000,
            max_trials_per_subject: 100,
        }
    }
}

/// What is wrong with one input file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputErrorKind {
    #[error("{bytes} bytes exceed the limit of {limit}")]
    TooLarge { bytes: u64, limit: u64 },
    #[error("more than {limit} data rows")]
    TooManyRows { limit: usize },
    #[error("is not UTF-8 text")]
    NotUtf8,
    #[error("is empty (no header line)")]
    Empty,
    #[error("the header has no column `{0}`")]
    MissingColumn(String),
    #[error("has {found} fields, the header has {expected} (truncated file?)")]
    FieldCount { found: usize, expected: usize },
    #[error("column `{column}`: `{text}` is not a finite number")]
    BadNumber { column: String, text: String },
    #[error("time goes backwards or repeats: {t_s} s after {previous_s} s")]
    TimeBackwards { t_s: f64, previous_s: f64 },
    #[error("gap of {gap_s:.4} s before this row (sample period {period_s:.4} s)")]
    Gap { gap_s: f64, period_s: f64 },
    #[error("sample rate {found_hz:.1} Hz, the rig's {stream} stream runs at {expected_hz} Hz")]
    Rate {
        stream: &'static str,
        found_hz: f64,
        expected_hz: f64,
    },
    #[error("needs at least {needed} data rows, has {found}")]
    TooFewRows { needed: usize, found: usize },
    #[error("{0}")]
    Toml(String),
    #[error("`{field}` {reason}")]
    Field { field: String, reason: String },
    #[error("is missing")]
    Missing,
    #[error(
        "`{0}` is not a trial name (mvic-biceps-N, mvic-triceps-N, slow-N, fast-biceps-N, fast-triceps-N)"
    )]
    UnknownTrial(String),
    #[error("no subject.toml found: a subject is a directory holding one")]
    NoSubjects,
    #[error("{0}")]
    Dataset(String),
}

/// An input refused: the file (path inside the dataset), the 1-based line where known, and
/// what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct InputError {
    pub file: String,
    pub line: Option<usize>,
    pub kind: InputErrorKind,
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: {}", self.file, l, self.kind),
            None => write!(f, "{}: {}", self.file, self.kind),
        }
    }
}

fn err(file: &str, line: Option<usize>, kind: InputErrorKind) -> InputError {
    InputError {
        file: file.to_string(),
        line,
        kind,
    }
}

/// A muscle group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Muscle {
    /// Stretched by extension (the elbow angle grows).
    Biceps,
    /// Stretched by flexion.
    Triceps,
}

impl Muscle {
    pub fn as_str(self) -> &'static str {
        match self {
            Muscle::Biceps => "biceps",
            Muscle::Triceps => "triceps",
        }
    }
}

/// What a subject presents with (the research's four groups, table 5.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    Spasticity,
    LeadPipe,
    Cogwheel,
    Healthy,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

/// `subject.toml`.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SubjectInfo {
    pub id: String,
    pub condition: Condition,
    /// MAS 0–4 of the biceps (1+ is written 2, the research's convention, table 5.1).
    #[serde(default)]
    pub biceps_mas: Option<u8>,
    #[serde(default)]
    pub triceps_mas: Option<u8>,
    /// UPDRS rigidity score 0–4 (rigidity subjects).
    #[serde(default)]
    pub updrs: Option<u8>,
    pub body_mass_kg: f64,
    pub upper_arm_length_m: f64,
    /// Elbow axis to ulnar styloid: the forearm + hand segment of the anthropometric table.
    pub forearm_length_m: f64,
    /// Elbow axis to the F/T sensor's centre, measured with a tape before the test (5.1).
    pub lf_m: f64,
    pub clinician: String,
    pub side: Side,
    /// Elbow contracture found by the clinician (inclusion rule a: the subject is excluded).
    #[serde(default)]
    pub contracture: bool,
}

impl SubjectInfo {
    /// The MAS level of `muscle`, if recorded.
    pub fn mas(&self, muscle: Muscle) -> Option<u8> {
        match muscle {
            Muscle::Biceps => self.biceps_mas,
            Muscle::Triceps => self.triceps_mas,
        }
    }
}

/// Which protocol step a trial directory records (seed 5.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "muscle")]
pub enum TrialKind {
    /// Maximum voluntary isometric contraction (three per muscle): EMG only.
    Mvic(Muscle),
    /// Slow extension–flexion cycles (< 30 °/s, five cycles).
    Slow,
    /// A fast stretch of the muscle at the clinician's preferred speed (three per muscle).
    Fast(Muscle),
}

impl TrialKind {
    /// **[choice]** The trial's kind comes from its directory name.
    fn parse(name: &str) -> Option<Self> {
        let mut parts = name.split('-');
        let first = parts.next()?;
        let muscle = |s: Option<&str>| match s {
            Some("biceps") => Some(Muscle::Biceps),
            Some("triceps") => Some(Muscle::Triceps),
            _ => None,
        };
        let kind = match first {
            "mvic" => TrialKind::Mvic(muscle(parts.next())?),
            "fast" => TrialKind::Fast(muscle(parts.next())?),
            "slow" => TrialKind::Slow,
            _ => return None,
        };
        let n = parts.next()?;
        if parts.next().is_some() || n.is_empty() || !n.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        Some(kind)
    }
}

/// One IMU stream (`imu_upper.csv`, `imu_forearm.csv`): the module's inclination in the
/// sagittal plane and its gyroscope rate about the elbow axis.
///
/// **[choice]** Angles are counter-clockwise from the horizontal, seen from the tested side:
/// φu is the upper arm's *proximal* direction (elbow → shoulder), φf the forearm's distal one
/// (elbow → wrist), so that θE = φf − φu is the included elbow angle (180° straight, the
/// trainer's convention: 45° flexed … 150° extended) and gravity's torque on the forearm about
/// the elbow is −m·g·LfCOM·cos φf, as (5.2) writes it. The inclination is the module's own
/// (the MPU 6050's on-board fusion); fusing raw accelerometer and gyroscope data, and the
/// Seel et al. joint-axis alignment the seed proposes (5.7), are not done here.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuStream {
    pub file: String,
    pub t_s: Vec<f64>,
    pub angle_deg: Vec<f64>,
    pub gyro_dps: Vec<f64>,
    pub sync: Vec<f64>,
}

/// The wrist F/T sensor (`ft.csv`). **[choice]** Its y axis is parallel to the elbow axis and
/// its z axis perpendicular to the forearm in the sagittal plane, both signed so that τy and
/// Fz·Lf are positive toward extension (counter-clockwise, like φ): (5.1) τclinician = τy +
/// Fz·Lf. The other four channels are recorded but not used.
#[derive(Debug, Clone, PartialEq)]
pub struct FtStream {
    pub file: String,
    pub t_s: Vec<f64>,
    pub fz_n: Vec<f64>,
    pub ty_nm: Vec<f64>,
    pub sync: Vec<f64>,
}

/// The wireless sEMG (`emg.csv`), both channels on the receiver's clock.
#[derive(Debug, Clone, PartialEq)]
pub struct EmgStream {
    pub file: String,
    pub t_s: Vec<f64>,
    pub biceps_mv: Vec<f64>,
    pub triceps_mv: Vec<f64>,
    pub sync: Vec<f64>,
}

/// One trial directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// The directory name (`fast-biceps-2`).
    pub name: String,
    pub kind: TrialKind,
    /// Present for slow and fast trials.
    pub rig: Option<RigStreams>,
    pub emg: EmgStream,
}

/// The PVRM's streams of a stretch trial.
#[derive(Debug, Clone, PartialEq)]
pub struct RigStreams {
    pub imu_upper: ImuStream,
    pub imu_forearm: ImuStream,
    pub ft: FtStream,
}

/// One subject directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Subject {
    /// The directory's path inside the dataset.
    pub dir: String,
    pub info: SubjectInfo,
    pub trials: Vec<Trial>,
}

/// A parsed, validated dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    pub subjects: Vec<Subject>,
    /// SHA-256 over every file (sorted by path: path, NUL, length, bytes), hex.
    pub sha256: String,
    pub total_bytes: u64,
}

/// The rig's nominal sample rates (seed 5.4).
pub const IMU_HZ: f64 = 100.0;
pub const FT_HZ: f64 = 400.0;
pub const EMG_HZ: f64 = 1600.0;

/// **[choice]** A row more than 1.5 nominal periods after the previous one is a gap: the
/// zero-phase filters and the alignment assume uniform sampling, so a gap is refused, not
/// bridged.
const GAP_FACTOR: f64 = 1.5;
/// **[choice]** A file's median rate may differ from the nominal one by 2 % (clock drift is
/// parts per million; anything larger is another configuration).
const RATE_TOLERANCE: f64 = 0.02;
/// The shortest stream the 4th-order zero-phase filters can run on (pad length 15) with room.
const MIN_ROWS: usize = 32;

/// Plain decimals (`-123.4567`, the rig's and `synth`'s form) without the general parser:
/// at most 19 digits, a mantissa below 2^53 and at most 22 decimals, so `m / 10^k` is one
/// correctly rounded division of two exact values and equals what `str::parse` returns
/// (Clinger's fast path). Anything else (exponents, long mantissas) returns None and goes to
/// `str::parse`.
fn fast_f64(s: &str) -> Option<f64> {
    const POW10: [f64; 23] = [
        1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
        1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
    ];
    let b = s.as_bytes();
    let (neg, start) = match b.first() {
        Some(b'-') => (true, 1),
        Some(b'+') => (false, 1),
        _ => (false, 0),
    };
    let (mut m, mut digits, mut frac, mut dot) = (0u64, 0usize, 0usize, false);
    for &c in &b[start..] {
        match c {
            b'0'..=b'9' => {
                digits += 1;
                if digits > 19 {
                    return None;
                }
                m = m * 10 + u64::from(c - b'0');
                if dot {
                    frac += 1;
                }
            }
            b'.' if !dot => dot = true,
            _ => return None,
        }
    }
    if digits == 0 || m > (1u64 << 53) || frac >= POW10.len() {
        return None;
    }
    let v = m as f64 / POW10[frac];
    Some(if neg { -v } else { v })
}

struct Table {
    columns: Vec<Vec<f64>>,
}

/// Parses a numeric CSV with a header; returns the wanted columns in order.
fn parse_csv(
    file: &str,
    bytes: &[u8],
    wanted: &[&str],
    limits: &Limits,
) -> Result<Table, InputError> {
    let text = std::str::from_utf8(bytes).map_err(|_| err(file, None, InputErrorKind::NotUtf8))?;
    // The header: the first line that is not blank.
    let (mut pos, mut line_no) = (0usize, 1usize);
    let header = loop {
        if pos >= text.len() {
            return Err(err(file, None, InputErrorKind::Empty));
        }
        let end = text[pos..].find('\n').map_or(text.len(), |e| pos + e);
        let line = text[pos..end].trim_end_matches('\r');
        pos = end + 1;
        line_no += 1;
        if !line.trim().is_empty() {
            break (line_no - 1, line);
        }
    };
    let names: Vec<&str> = header.1.split(',').map(str::trim).collect();
    let index: Vec<usize> = wanted
        .iter()
        .map(|w| {
            names.iter().position(|n| n == w).ok_or_else(|| {
                err(
                    file,
                    Some(header.0),
                    InputErrorKind::MissingColumn(w.to_string()),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    // Which wanted column (if any) each field feeds; rows are counted up front so the
    // columns are allocated once.
    let mut slot = vec![usize::MAX; names.len()];
    for (c, &k) in index.iter().enumerate() {
        slot[k] = c;
    }
    let rows = bytes
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        .min(limits.max_rows)
        + 1;
    let mut columns: Vec<Vec<f64>> = (0..wanted.len())
        .map(|_| Vec::with_capacity(rows))
        .collect();
    // One pass over the bytes: a field ends at `,`, a row at `\n` (a `\r` before it is
    // dropped); blank lines are skipped.
    let n = bytes.len();
    while pos < n {
        match bytes[pos] {
            b'\n' => {
                pos += 1;
                line_no += 1;
                continue;
            }
            b'\r' if pos + 1 < n && bytes[pos + 1] == b'\n' => {
                pos += 2;
                line_no += 1;
                continue;
            }
            _ => {}
        }
        if columns[0].len() >= limits.max_rows {
            return Err(err(
                file,
                Some(line_no),
                InputErrorKind::TooManyRows {
                    limit: limits.max_rows,
                },
            ));
        }
        let mut found = 0usize;
        loop {
            let start = pos;
            while pos < n && bytes[pos] != b',' && bytes[pos] != b'\n' {
                pos += 1;
            }
            let mut end = pos;
            if end > start && bytes[end - 1] == b'\r' && (pos == n || bytes[pos] == b'\n') {
                end -= 1;
            }
            if let Some(&c) = slot.get(found)
                && c != usize::MAX
            {
                // Field boundaries are ASCII, so the slice is valid UTF-8.
                let s = text[start..end].trim();
                match fast_f64(s).map_or_else(|| s.parse::<f64>(), Ok) {
                    Ok(v) if v.is_finite() => columns[c].push(v),
                    _ => {
                        return Err(err(
                            file,
                            Some(line_no),
                            InputErrorKind::BadNumber {
                                column: wanted[c].to_string(),
                                text: s.chars().take(40).collect(),
                            },
                        ));
                    }
                }
            }
            found += 1;
            if pos < n && bytes[pos] == b',' {
                pos += 1;
                continue;
            }
            break;
        }
        if found != names.len() {
            return Err(err(
                file,
                Some(line_no),
                InputErrorKind::FieldCount {
                    found,
                    expected: names.len(),
                },
            ));
        }
        pos += 1;
        line_no += 1;
    }
    Ok(Table { columns })
}

/// Checks a stream's time column and returns it; `first_data_line` maps row → line.
fn check_time(
    file: &str,
    bytes: &[u8],
    t: &[f64],
    stream: &'static str,
    expected_hz: f64,
) -> Result<(), InputError> {
    let line_of = |row: usize| line_of_row(bytes, row);
    if t.len() < MIN_ROWS {
        return Err(err(
            file,
            None,
            InputErrorKind::TooFewRows {
                needed: MIN_ROWS,
                found: t.len(),
            },
        ));
    }
    for k in 1..t.len() {
        if t[k] <= t[k - 1] {
            return Err(err(
                file,
                Some(line_of(k)),
                InputErrorKind::TimeBackwards {
                    t_s: t[k],
                    previous_s: t[k - 1],
                },
            ));
        }
    }
    let mut dts: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let mid = dts.len() / 2;
    let median = *dts.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    let found_hz = 1.0 / median;
    if ((found_hz - expected_hz) / expected_hz).abs() > RATE_TOLERANCE {
        return Err(err(
            file,
            None,
            InputErrorKind::Rate {
                stream,
                found_hz,
                expected_hz,
            },
        ));
    }
    let period = 1.0 / expected_hz;
    for k in 1..t.len() {
        let gap = t[k] - t[k - 1];
        if gap > GAP_FACTOR * period {
            return Err(err(
                file,
                Some(line_of(k)),
                InputErrorKind::Gap {
                    gap_s: gap,
                    period_s: period,
                },
            ));
        }
    }
    Ok(())
}

/// The 1-based line of data row `row` (0-based), counting the header and skipping blank
/// lines the way `parse_csv` does. Only called on the error path.
fn line_of_row(bytes: &[u8], row: usize) -> usize {
    let text = String::from_utf8_lossy(bytes);
    let mut seen_header = false;
    let mut data = 0usize;
    for (i, line) in text.split('\n').enumerate() {
        if line.trim_end_matches('\r').trim().is_empty() {
            continue;
        }
        if !seen_header {
            seen_header = true;
            continue;
        }
        if data == row {
            return i + 1;
        }
        data += 1;
    }
    0
}

fn imu(file: &str, bytes: &[u8], limits: &Limits) -> Result<ImuStream, InputError> {
    let t = parse_csv(
        file,
        bytes,
        &["t_s", "angle_deg", "gyro_dps", "sync"],
        limits,
    )?;
    let mut c = t.columns.into_iter();
    let (t_s, angle_deg, gyro_dps, sync) = (
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
    );
    check_time(file, bytes, &t_s, "IMU", IMU_HZ)?;
    Ok(ImuStream {
        file: file.to_string(),
        t_s,
        angle_deg,
        gyro_dps,
        sync,
    })
}

fn ft(file: &str, bytes: &[u8], limits: &Limits) -> Result<FtStream, InputError> {
    let t = parse_csv(file, bytes, &["t_s", "fz_n", "ty_nm", "sync"], limits)?;
    let mut c = t.columns.into_iter();
    let (t_s, fz_n, ty_nm, sync) = (
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
    );
    check_time(file, bytes, &t_s, "F/T", FT_HZ)?;
    Ok(FtStream {
        file: file.to_string(),
        t_s,
        fz_n,
        ty_nm,
        sync,
    })
}

fn emg(file: &str, bytes: &[u8], limits: &Limits) -> Result<EmgStream, InputError> {
    let t = parse_csv(
        file,
        bytes,
        &["t_s", "biceps_mv", "triceps_mv", "sync"],
        limits,
    )?;
    let mut c = t.columns.into_iter();
    let (t_s, biceps_mv, triceps_mv, sync) = (
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
        c.next().unwrap_or_default(),
    );
    check_time(file, bytes, &t_s, "sEMG", EMG_HZ)?;
    Ok(EmgStream {
        file: file.to_string(),
        t_s,
        biceps_mv,
        triceps_mv,
        sync,
    })
}

/// The 1-based line of a byte offset.
fn line_at(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The line on which `key =` is written, if it is.
fn line_of_key(text: &str, key: &str) -> Option<usize> {
    text.lines()
        .position(|l| {
            let l = l.trim_start();
            l.strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with('='))
        })
        .map(|i| i + 1)
}

fn subject_info(file: &str, bytes: &[u8]) -> Result<SubjectInfo, InputError> {
    let text = std::str::from_utf8(bytes).map_err(|_| err(file, None, InputErrorKind::NotUtf8))?;
    let info: SubjectInfo = toml::from_str(text).map_err(|e| {
        let line = e.span().map(|s| line_at(text, s.start));
        err(
            file,
            line,
            InputErrorKind::Toml(e.message().trim().replace('\n', " ")),
        )
    })?;
    let field = |name: &str, reason: String| {
        err(
            file,
            line_of_key(text, name),
            InputErrorKind::Field {
                field: name.to_string(),
                reason,
            },
        )
    };
    let range = |name: &str, v: f64, lo: f64, hi: f64| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(field(name, format!("must be within [{lo}, {hi}], got {v}")))
        }
    };
    range("body_mass_kg", info.body_mass_kg, 20.0, 250.0)?;
    range("upper_arm_length_m", info.upper_arm_length_m, 0.1, 0.6)?;
    range("forearm_length_m", info.forearm_length_m, 0.1, 0.6)?;
    range("lf_m", info.lf_m, 0.02, 0.8)?;
    for (name, v) in [
        ("biceps_mas", info.biceps_mas),
        ("triceps_mas", info.triceps_mas),
        ("updrs", info.updrs),
    ] {
        if let Some(v) = v
            && v > 4
        {
            return Err(field(name, format!("must be 0–4, got {v}")));
        }
    }
    if info.id.is_empty() || info.id.len() > 64 {
        return Err(field("id", "must be 1–64 characters".into()));
    }
    match info.condition {
        Condition::Spasticity if info.biceps_mas.is_none() && info.triceps_mas.is_none() => {
            return Err(field(
                "condition",
                "is spasticity: give biceps_mas and/or triceps_mas".into(),
            ));
        }
        Condition::LeadPipe | Condition::Cogwheel if info.updrs.is_none() => {
            return Err(field("condition", "is rigidity: give updrs".into()));
        }
        _ => {}
    }
    Ok(info)
}

impl Dataset {
    /// Parses a dataset from `(path inside the dataset, bytes)` pairs (`/`-separated paths).
    /// A subject is every directory holding a `subject.toml`; its trials are its direct
    /// subdirectories. Files outside subjects (a README, a `truth.json`) are ignored.
    pub fn from_files<I, P, B>(files: I, limits: &Limits) -> Result<Dataset, InputError>
    where
        I: IntoIterator<Item = (P, B)>,
        P: Into<String>,
        B: AsRef<[u8]>,
    {
        let mut map: BTreeMap<String, B> = BTreeMap::new();
        let mut total = 0u64;
        for (p, b) in files {
            let path = p.into().replace('\\', "/");
            let len = b.as_ref().len() as u64;
            if len > limits.max_file_bytes {
                return Err(err(
                    &path,
                    None,
                    InputErrorKind::TooLarge {
                        bytes: len,
                        limit: limits.max_file_bytes,
                    },
                ));
            }
            total += len;
            if total > limits.max_total_bytes {
                return Err(err(
                    &path,
                    None,
                    InputErrorKind::Dataset(format!(
                        "the dataset exceeds {} bytes",
                        limits.max_total_bytes
                    )),
                ));
            }
            if path.split('/').any(|c| c == "..") {
                return Err(err(
                    &path,
                    None,
                    InputErrorKind::Dataset("paths may not contain `..`".into()),
                ));
            }
            map.insert(path, b);
        }
        let mut hasher = Sha256::new();
        for (p, b) in &map {
            hasher.update(p.as_bytes());
            hasher.update([0u8]);
            hasher.update((b.as_ref().len() as u64).to_le_bytes());
            hasher.update(b.as_ref());
        }
        let sha256 = hasher
            .finalize()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>();

        let subject_dirs: Vec<String> = map
            .keys()
            .filter_map(|p| p.strip_suffix("subject.toml"))
            .filter(|d| d.is_empty() || d.ends_with('/'))
            .map(str::to_string)
            .collect();
        if subject_dirs.is_empty() {
            return Err(err("(dataset)", None, InputErrorKind::NoSubjects));
        }
        if subject_dirs.len() > limits.max_subjects {
            return Err(err(
                "(dataset)",
                None,
                InputErrorKind::Dataset(format!(
                    "{} subjects exceed the limit of {}",
                    subject_dirs.len(),
                    limits.max_subjects
                )),
            ));
        }
        let mut subjects = Vec::with_capacity(subject_dirs.len());
        for dir in subject_dirs {
            let toml_path = format!("{dir}subject.toml");
            let info = subject_info(&toml_path, map[&toml_path].as_ref())?;
            // Trial directories: direct subdirectories of the subject.
            let mut trial_names: Vec<String> = map
                .keys()
                .filter_map(|p| p.strip_prefix(&dir))
                .filter_map(|rest| rest.split_once('/').map(|(d, _)| d.to_string()))
                .collect();
            trial_names.dedup();
            if trial_names.len() > limits.max_trials_per_subject {
                return Err(err(
                    &dir,
                    None,
                    InputErrorKind::Dataset(format!(
                        "{} trials exceed the limit of {}",
                        trial_names.len(),
                        limits.max_trials_per_subject
                    )),
                ));
            }
            let mut trials = Vec::with_capacity(trial_names.len());
            for name in trial_names {
                // A nested subject (a directory with its own subject.toml) is not a trial.
                if map.contains_key(&format!("{dir}{name}/subject.toml")) {
                    continue;
                }
                let kind = TrialKind::parse(&name).ok_or_else(|| {
                    err(
                        &format!("{dir}{name}/"),
                        None,
                        InputErrorKind::UnknownTrial(name.clone()),
                    )
                })?;
                let get = |f: &str| {
                    let path = format!("{dir}{name}/{f}");
                    match map.get(&path) {
                        Some(b) => Ok((path, b.as_ref())),
                        None => Err(err(&path, None, InputErrorKind::Missing)),
                    }
                };
                let (p, b) = get("emg.csv")?;
                let emg = emg(&p, b, limits)?;
                let rig = match kind {
                    TrialKind::Mvic(_) => None,
                    TrialKind::Slow | TrialKind::Fast(_) => {
                        let (p, b) = get("imu_upper.csv")?;
                        let imu_upper = imu(&p, b, limits)?;
                        let (p, b) = get("imu_forearm.csv")?;
                        let imu_forearm = imu(&p, b, limits)?;
                        let (p, b) = get("ft.csv")?;
                        let ft = ft(&p, b, limits)?;
                        Some(RigStreams {
                            imu_upper,
                            imu_forearm,
                            ft,
                        })
                    }
                };
                trials.push(Trial {
                    name,
                    kind,
                    rig,
                    emg,
                });
            }
            subjects.push(Subject {
                dir: dir.trim_end_matches('/').to_string(),
                info,
                trials,
            });
        }
        Ok(Dataset {
            subjects,
            sha256,
            total_bytes: total,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trial_names() {
        assert_eq!(
            TrialKind::parse("fast-biceps-2"),
            Some(TrialKind::Fast(Muscle::Biceps))
        );
        assert_eq!(
            TrialKind::parse("mvic-triceps-1"),
            Some(TrialKind::Mvic(Muscle::Triceps))
        );
        assert_eq!(TrialKind::parse("slow-1"), Some(TrialKind::Slow));
        for bad in [
            "fast-biceps",
            "fast-quads-1",
            "slow-x",
            "fast-biceps-1-2",
            "x-1",
        ] {
            assert_eq!(TrialKind::parse(bad), None, "{bad}");
        }
    }

    #[test]
    fn the_fast_number_path_agrees_with_str_parse() {
        for s in [
            "0",
            "-0.0000",
            "123.4567",
            "-98.76543",
            "0.000001",
            "1.",
            ".5",
            "+3.25",
            "9007199254740992",
            "0.1",
            "2.675",
            "1234567.891011",
        ] {
            assert_eq!(
                fast_f64(s).map(f64::to_bits),
                s.parse::<f64>().ok().map(f64::to_bits),
                "{s}"
            );
        }
        // Outside the fast path: left to `str::parse`.
        for s in [
            "1e5",
            "",
            "-",
            ".",
            "1.2.3",
            "nan",
            "12345678901234567890",
            "9007199254740993",
            "-0.30000000000000004",
        ] {
            assert_eq!(fast_f64(s), None, "{s}");
        }
    }

    #[test]
    fn row_lines_skip_the_header_and_blank_lines() {
        let csv = b"t_s,x\n\n0,1\n0.1,2\n\n0.2,3\n";
        assert_eq!(line_of_row(csv, 0), 3);
        assert_eq!(line_of_row(csv, 2), 6);
    }
}
