//! Clinical quantification (seed ch. 5, §4.2B(5)): recordings of clinicians stretching
//! patients' elbows on the PVRM rig in; per trial, per subject and per MAS level catch
//! angle, H and Q out; and the behaviour parameter set a trainer loads.
//!
//! The surface: [`Dataset::from_files`] parses a dataset from in-memory `(path, bytes)` pairs
//! (no disk needed: a server can feed it a zip's entries) under [`Limits`], refusing with an
//! [`InputError`] that names the file and the line; [`analyze`] runs the processing of seed
//! 5.5 and the extraction of §4.2B(5) with an optional progress callback that may stop it;
//! [`parameter_set`] writes the gateway's behaviour-set TOML; [`synth`] makes synthetic
//! patients in the recording format (how the pipeline is tested — not evidence about
//! patients). Everything here is pure: no I/O, no clock. The CLI (`main.rs`) is the edge.
//!
//! Every resolution of what the research leaves open is marked **[choice]** beside it and
//! listed in `pvrm/README.md`.

#![forbid(unsafe_code)]

mod align;
mod analysis;
mod filter;
mod format;
mod params;
mod process;
pub mod synth;

pub use align::{AlignError, ClockMap};
pub use analysis::{
    Analysis, AnalysisConfig, AnalysisError, Cancelled, Decision, ExtractConfig, LevelSummary,
    RESEARCH, ResearchLevel, Rule, Stat, SubjectMean, SubjectReport, TrialMetrics, TrialReport,
    analyze, level_table, levels, subject_table, trial_table,
};
pub use filter::{
    FilterError, Section, Sos, butter_bandpass, butter_lowpass, detrend_linear, gradient, iirnotch,
    moving_mean,
};
pub use format::{
    Condition, Dataset, EMG_HZ, FT_HZ, IMU_HZ, InputError, InputErrorKind, Limits, Muscle, Side,
    Subject, SubjectInfo, TrialKind,
};
pub use params::{ARM_DEFAULT, LevelsInput, ParamsError, parameter_set, parameter_set_version};
pub use process::{ProcessConfig, Segment, emg_envelope_chain};
