//! `pvrm` — clinical quantification of spasticity (seed ch. 5): synthetic patients, the
//! analysis of recordings, and the behaviour parameter set made from it.
//!
//! ```text
//! pvrm synth --out /tmp/cohort --seed 7            # 10 synthetic subjects per MAS level
//! pvrm analyze /tmp/cohort --format table          # per trial, per subject, per level
//! pvrm analyze /tmp/cohort --format json > a.json
//! pvrm params --analysis a.json --name pvrm-cohort --out pvrm-cohort.toml
//! pvrm bench                                       # 110 subjects × 20 stretch trials
//! ```
//!
//! The recording format is documented in `pvrm/README.md`. Synthetic subjects are how the
//! pipeline is tested; they are not evidence about patients.

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use pvrm::synth::{self, Noise, SynthConfig};
use pvrm::{AnalysisConfig, Dataset, Limits};
use std::io::Write;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "pvrm",
    version,
    about = "Clinical quantification of spasticity (seed ch. 5)"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Table,
}

#[derive(Clone, Copy, ValueEnum)]
enum NoiseLevel {
    Realistic,
    None,
}

#[derive(Subcommand)]
enum Cmd {
    /// Write a synthetic cohort in the recording format (and its truth.json).
    Synth {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Spasticity subjects per MAS level.
        #[arg(long, default_value_t = 10)]
        per_level: usize,
        /// Also rigidity (lead-pipe, cogwheel, UPDRS 1–3) and healthy subjects.
        #[arg(long)]
        rigidity: bool,
        #[arg(long, default_value_t = 3)]
        fast_per_muscle: usize,
        #[arg(long, default_value_t = 5)]
        slow_cycles: usize,
        #[arg(long, value_enum, default_value = "realistic")]
        noise: NoiseLevel,
        /// Fast trials per subject with a voluntary contraction (to be rejected).
        #[arg(long, default_value_t = 0)]
        voluntary: usize,
    },
    /// Analyse recordings: every DIR is searched for subject directories.
    Analyze {
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        #[arg(long, value_enum, default_value = "table")]
        format: Format,
        /// Keep each stretch trial's series (100 Hz) in the JSON, for plots.
        #[arg(long)]
        series: bool,
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Turn an analysis (`analyze --format json`) into a behaviour parameter set.
    Params {
        #[arg(long)]
        analysis: PathBuf,
        #[arg(long)]
        name: String,
        #[arg(long)]
        out: PathBuf,
        /// The base set (default: the built-in copy of gateway/params/arm-default.toml).
        #[arg(long)]
        base: Option<PathBuf>,
    },
    /// Time the analysis of a synthetic 110-subject cohort (table 5.3's recruitment).
    Bench {
        #[arg(long, default_value_t = 10)]
        per_group: usize,
        /// Fast stretches per muscle group (10 → 20 stretch trials per subject).
        #[arg(long, default_value_t = 10)]
        fast_per_muscle: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Cmd::Synth {
            out,
            seed,
            per_level,
            rigidity,
            fast_per_muscle,
            slow_cycles,
            noise,
            voluntary,
        } => {
            let cfg = SynthConfig {
                seed,
                subjects_per_level: per_level,
                rigidity_and_healthy: rigidity,
                fast_per_muscle,
                slow_cycles,
                noise: match noise {
                    NoiseLevel::Realistic => Noise::REALISTIC,
                    NoiseLevel::None => Noise::NONE,
                },
                voluntary_trials: voluntary,
                ..SynthConfig::default()
            };
            let mut truth = vec![];
            let n = synth::cohort_size(&cfg);
            for i in 0..n {
                let (files, t) = synth::subject(&cfg, i);
                for (path, bytes) in files {
                    let p = out.join(&path);
                    if let Some(parent) = p.parent() {
                        std::fs::create_dir_all(parent)
                            .with_context(|| format!("failed to create {}", parent.display()))?;
                    }
                    std::fs::write(&p, bytes)
                        .with_context(|| format!("failed to write {}", p.display()))?;
                }
                truth.push(t);
                eprint!("\rsubject {}/{n}", i + 1);
            }
            eprintln!();
            let truth_json = serde_json::json!({
                "note": "synthetic subjects written by `pvrm synth`: not evidence about patients",
                "config": cfg,
                "subjects": truth,
            });
            std::fs::write(
                out.join("truth.json"),
                serde_json::to_vec_pretty(&truth_json)?,
            )
            .context("failed to write truth.json")?;
            Ok(())
        }
        Cmd::Analyze {
            dirs,
            format,
            series,
            out,
        } => {
            let limits = Limits::default();
            let mut files = vec![];
            for d in &dirs {
                read_dir_files(d, &limits, &mut files)?;
            }
            let ds = Dataset::from_files(files, &limits).context("the dataset was refused")?;
            let config = AnalysisConfig {
                keep_series: series,
                ..AnalysisConfig::default()
            };
            let a = pvrm::analyze(&ds, &config, |done, total| {
                eprint!("\ranalysed {done}/{total} subjects");
                ControlFlow::Continue(())
            })?;
            eprintln!();
            let text = match format {
                Format::Json => serde_json::to_string_pretty(&a)?,
                Format::Table => format!(
                    "dataset sha256 {}\n\n{}\n{}\n{}",
                    a.dataset_sha256,
                    pvrm::trial_table(&a),
                    pvrm::subject_table(&a),
                    pvrm::level_table(&a)
                ),
            };
            match out {
                Some(p) => std::fs::write(&p, text)
                    .with_context(|| format!("failed to write {}", p.display()))?,
                None => {
                    let mut o = std::io::stdout().lock();
                    o.write_all(text.as_bytes())?;
                    o.write_all(b"\n")?;
                }
            }
            Ok(())
        }
        Cmd::Params {
            analysis,
            name,
            out,
            base,
        } => {
            let text = std::fs::read_to_string(&analysis)
                .with_context(|| format!("failed to read {}", analysis.display()))?;
            let input: pvrm::LevelsInput = serde_json::from_str(&text)
                .with_context(|| format!("{} is not a `pvrm analyze` JSON", analysis.display()))?;
            let base_text = match &base {
                Some(p) => std::fs::read_to_string(p)
                    .with_context(|| format!("failed to read {}", p.display()))?,
                None => pvrm::ARM_DEFAULT.to_string(),
            };
            let set = pvrm::parameter_set(&input, &name, &base_text)?;
            std::fs::write(&out, set)
                .with_context(|| format!("failed to write {}", out.display()))?;
            eprintln!(
                "wrote {}; check it with `gateway simulate --trainer arm --condition sp-biceps-2 --maneuver passive-stretch --params {}`",
                out.display(),
                out.display()
            );
            Ok(())
        }
        Cmd::Bench {
            per_group,
            fast_per_muscle,
            seed,
        } => bench(per_group, fast_per_muscle, seed),
    }
}

/// Collects every file under `dir`, paths relative to `dir`'s parent (so a subject directory
/// and a cohort directory both work), refusing a file over the size limit before reading it.
fn read_dir_files(
    dir: &Path,
    limits: &Limits,
    out: &mut Vec<(String, Vec<u8>)>,
) -> anyhow::Result<()> {
    let root = dir.parent().unwrap_or(Path::new(""));
    let mut stack = vec![dir.to_path_buf()];
    if !dir.is_dir() {
        bail!("{} is not a directory", dir.display());
    }
    while let Some(d) = stack.pop() {
        for entry in
            std::fs::read_dir(&d).with_context(|| format!("failed to list {}", d.display()))?
        {
            let entry = entry?;
            let path = entry.path();
            let meta = entry.metadata()?;
            if meta.is_dir() {
                stack.push(path);
            } else if meta.is_file() {
                let rel = path
                    .strip_prefix(root)
                    .unwrap_or(&path)
                    .to_string_lossy()
                    .replace('\\', "/");
                if meta.len() > limits.max_file_bytes {
                    bail!(
                        "{rel}: {} bytes exceed the limit of {}",
                        meta.len(),
                        limits.max_file_bytes
                    );
                }
                let bytes =
                    std::fs::read(&path).with_context(|| format!("failed to read {rel}"))?;
                out.push((rel, bytes));
            }
        }
    }
    Ok(())
}

/// This thread's CPU time so far, s (Linux `schedstat`: time on the CPU, ns), so that the
/// figure does not count the time the machine's other work kept it waiting.
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn bench(per_group: usize, fast_per_muscle: usize, seed: u64) -> anyhow::Result<()> {
    let cfg = SynthConfig {
        seed,
        subjects_per_level: per_group,
        rigidity_and_healthy: true,
        fast_per_muscle,
        ..SynthConfig::default()
    };
    let n = synth::cohort_size(&cfg);
    let config = AnalysisConfig::default();
    let limits = Limits::default();
    let (mut parse_s, mut analyze_s, mut bytes, mut trials) = (0.0, 0.0, 0u64, 0usize);
    let mut cpu_s = 0.0;
    let mut reports = Vec::with_capacity(n);
    // One subject at a time: generating is not timed, and the cohort never sits in memory
    // at once (110 × 20 trials is ~1 GB of CSV).
    for i in 0..n {
        let (files, _) = synth::subject(&cfg, i);
        bytes += files.iter().map(|f| f.1.len() as u64).sum::<u64>();
        let c0 = thread_cpu_s();
        let t0 = Instant::now();
        let ds = Dataset::from_files(files, &limits)?;
        let t1 = Instant::now();
        let a = pvrm::analyze(&ds, &config, |_, _| ControlFlow::Continue(()))?;
        let t2 = Instant::now();
        if let (Some(c0), Some(c1)) = (c0, thread_cpu_s()) {
            cpu_s += c1 - c0;
        }
        parse_s += (t1 - t0).as_secs_f64();
        analyze_s += (t2 - t1).as_secs_f64();
        trials += a.subjects.iter().map(|s| s.trials.len()).sum::<usize>();
        reports.extend(a.subjects);
        eprint!("\rsubject {}/{n}", i + 1);
    }
    let t3 = Instant::now();
    let levels = pvrm::levels(&reports);
    let aggregate_s = t3.elapsed().as_secs_f64();
    eprintln!();
    println!(
        "{n} subjects, {trials} stretch trials (+ {} MVIC), {:.0} MB of CSV",
        n * 6,
        bytes as f64 / 1e6
    );
    println!("parse + validate: {parse_s:.2} s");
    println!("process + extract: {analyze_s:.2} s");
    println!("aggregate ({} levels): {:.4} s", levels.len(), aggregate_s);
    println!(
        "total: {:.2} s wall ({:.1} ms per subject), {cpu_s:.2} s on the CPU (one thread)",
        parse_s + analyze_s + aggregate_s,
        1e3 * (parse_s + analyze_s) / n as f64
    );
    Ok(())
}
