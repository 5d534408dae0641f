//! Parameter sets as data: every number a model, controller, plant or safety check uses.
//!
//! Two kinds of named, versioned TOML files live in `gateway/params/`:
//! - **behaviour sets** (`ankle-day1.toml`, `ankle-day2.toml`, `arm-default.toml`, ...): the
//!   seed's model parameters, what a trial records as its `parameter_set` (`name@version`);
//! - **hardware sets** (`sim-ankle.toml`, `sim-arm.toml`): the simulated plant, the virtual
//!   trainee, controller gains and safety limits of one trainer.
//!
//! Files are validated when loaded; a bad file gives a [`ParamError`] naming the file and the
//! key (`clonus.frequency_hz must be within [0.5, 20], got 40`). The built-in files are
//! compiled into the binary so the gateway runs from any directory; `load_file` reads others.
//! The parsed parameter structs are `Copy` and heap-free so the rt thread can own them.

use protocol::TrainerKind;
use serde::Deserialize;
use std::fmt;
use std::path::Path;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("{file}: {message}")]
    Syntax { file: String, message: String },
    #[error("{file}: `{key}` {reason}")]
    Invalid {
        file: String,
        key: String,
        reason: String,
    },
    #[error("{file}: cannot read: {message}")]
    Io { file: String, message: String },
    #[error("no parameter set named `{0}`")]
    Unknown(String),
    #[error("parameter set `{set}` is for the {found} trainer, not the {wanted}")]
    WrongTrainer {
        set: String,
        found: TrainerKind,
        wanted: TrainerKind,
    },
}

/// A parameter set's id as `name@version`, stored inline so it can cross the rt rings.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SetId {
    bytes: [u8; Self::CAP],
    len: u8,
}

impl SetId {
    pub const CAP: usize = 48;

    /// Builds `name@version`; names longer than the capacity are cut at a char boundary.
    pub fn new(name: &str, version: u32) -> Self {
        let s = format!("{name}@{version}");
        Self::from_str_lossy(&s)
    }

    fn from_str_lossy(s: &str) -> Self {
        let mut end = s.len().min(Self::CAP);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0u8; Self::CAP];
        bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        Self {
            bytes,
            len: end as u8,
        }
    }

    pub fn as_str(&self) -> &str {
        // Built only from a &str cut at a char boundary.
        std::str::from_utf8(&self.bytes[..self.len as usize]).unwrap_or("")
    }
}

impl fmt::Debug for SetId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}
impl fmt::Display for SetId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

// ---------------------------------------------------------------------------------------------
// Behaviour parameters (seed ch. 2–4; see ../shared/models.md)
// ---------------------------------------------------------------------------------------------

/// Ankle clonus (seed ch. 2, table 2.1, (2.2), (2.3)).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClonusParams {
    /// Dorsiflexion speed that must be exceeded to trigger.
    pub trigger_velocity_dps: f64,
    /// Dorsiflexion torque from the trainee that must be exceeded to trigger.
    pub trigger_torque_nm: f64,
    /// Dorsiflexion torque that sustains the oscillation once triggered.
    pub sustain_torque_nm: f64,
    /// A forefoot FSR above this force counts as hand contact.
    pub contact_threshold_n: f64,
    /// Inversion beyond this (negative I/E angle) blocks the trigger.
    pub inversion_tolerance_deg: f64,
    /// How long a fast-dorsiflexion event stays valid while the other criteria come true.
    pub trigger_window_ms: f64,
    pub kp_clonus_nm_per_deg: f64,
    pub kd_clonus_nm_per_dps: f64,
    pub kp_nonclonus_nm_per_deg: f64,
    pub kd_nonclonus_nm_per_dps: f64,
    pub amplitude_deg: f64,
    pub mean_deg: f64,
    pub frequency_hz: f64,
    /// Consecutive beats that make a clonus `sustained` (the seed's clinical definition: 5).
    pub sustained_beats: u32,
    /// Angle excursion that separates one beat from noise.
    pub beat_hysteresis_deg: f64,
    /// Low-pass applied to the trainee torque before the sustain check (averages a beat).
    pub sustain_filter_hz: f64,
    /// Cross-fade between the two impedance modes, so switching is not a torque step.
    pub mode_blend_ms: f64,
}

/// Achilles tendon reflex, DTR 2–4 (seed ch. 3, (3.1)–(3.3), fig. 3.3).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DtrParams {
    pub foot_inertia_kgm2: f64,
    pub foot_mass_kg: f64,
    pub foot_com_m: f64,
    pub kp_nm_per_deg: f64,
    pub kd_nm_s_per_rad: f64,
    /// Equilibrium of the joint impedance, positive = plantarflexion.
    pub equilibrium_deg: f64,
    /// Load-cell calibration `F = gain·ADC + offset`.
    pub adc_gain_n_per_count: f64,
    pub adc_offset_n: f64,
    pub tap_filter_hz: f64,
    /// Filtered tap force a valid tap must exceed, for DTR 2, 3, 4.
    pub tap_threshold_n: [f64; 3],
    /// Filtered force below which a tap is over (its peak is then judged).
    pub tap_release_n: f64,
    pub tap_angle_min_deg: f64,
    pub tap_angle_max_deg: f64,
    pub sweet_spot_length_mm: f64,
    pub sweet_spot_width_mm: f64,
    pub mock_force_n: f64,
    pub mock_duration_ms: f64,
    pub delay_ms: f64,
    /// Reflex gain G for DTR 2, 3, 4 (ratios 6 : 8 : 16.5, scaled for a 2 Nm DTR-2 peak).
    pub gain_nm_per_n: [f64; 3],
    pub first_order_pole_rad_s: f64,
    pub omega_n_rad_s: f64,
    pub zeta: f64,
    pub dtr4_clonus_beats: u32,
    pub dtr4_clonus_frequency_hz: f64,
    pub dtr4_clonus_amplitude_nm: f64,
    /// When the DTR-4 clonus beats start, after the tap is accepted.
    pub dtr4_clonus_start_ms: f64,
    /// No new tap is accepted for this long after a valid one.
    pub tap_refractory_ms: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnkleParams {
    pub clonus: ClonusParams,
    pub dtr: DtrParams,
}

/// The rendered human forearm (4.12).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForearmParams {
    pub inertia_kgm2: f64,
    pub mass_kg: f64,
    pub com_m: f64,
}

/// Lead-pipe rigidity (4.1).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeadPipeParams {
    pub velocity_threshold_dps: f64,
    /// τavg for UPDRS 1, 2, 3 while flexing.
    pub flexion_nm: [f64; 3],
    /// τavg for UPDRS 1, 2, 3 while extending.
    pub extension_nm: [f64; 3],
}

/// Cogwheel rigidity (4.2).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CogwheelParams {
    /// Cogs per second: the rectified modulation `|sin(π f t)|` repeats at `f`.
    pub frequency_hz: f64,
    pub ema_forgetting: f64,
    /// τavg scale for UPDRS 1, 2, 3 relative to lead-pipe (clinicians: CR too strong at 1–2).
    pub scale: [f64; 3],
}

/// Spasticity, Park et al. model with the seed's table 4.1 ((4.3)–(4.7)).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpasticityParams {
    pub pre_damping_nm_per_dps: f64,
    pub velocity_gate_dps: f64,
    pub catch_angle_deg: [f64; 4],
    /// H, applied to the stretch velocity in rad/s (see models.md).
    pub h_nm_per_rad_s: [f64; 4],
    pub q: [f64; 4],
    pub rom_deg: [f64; 4],
    pub d_deg: [f64; 4],
    pub k_post_nm_per_deg: [f64; 4],
    pub b_post_nm_per_dps: f64,
    pub k_rom_nm_per_deg: f64,
    pub b_rom_nm_per_dps: f64,
    pub beta_per_s: f64,
    /// Stretch speed that starts a pre-catch phase.
    pub motion_start_dps: f64,
    /// Speed against the stretch that counts as reversing (reset phase).
    pub reversal_dps: f64,
    /// How far back from the furthest stretch the limb must have gone to count as reversing.
    pub reversal_deg: f64,
    /// Rise time (raised cosine) of the catch and release edges per MAS level: a muscle
    /// cannot step its torque (electromechanical delay + twitch rise, tens of ms).
    pub edge_ms: [f64; 4],
    /// Triceps angles mirror the biceps ones: θ_triceps = mirror − θ_biceps.
    pub mirror_sum_deg: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    pub forearm: ForearmParams,
    pub lead_pipe: LeadPipeParams,
    pub cogwheel: CogwheelParams,
    pub spasticity: SpasticityParams,
}

/// The behaviour parameters of one trainer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BehaviorParams {
    Ankle(AnkleParams),
    Arm(ArmParams),
}

impl BehaviorParams {
    pub fn trainer(&self) -> TrainerKind {
        match self {
            BehaviorParams::Ankle(_) => TrainerKind::Ankle,
            BehaviorParams::Arm(_) => TrainerKind::Arm,
        }
    }
}

/// A named, versioned behaviour set.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSet {
    pub name: String,
    pub version: u32,
    pub description: String,
    pub behavior: BehaviorParams,
}

impl ParamSet {
    pub fn id(&self) -> SetId {
        SetId::new(&self.name, self.version)
    }
    pub fn trainer(&self) -> TrainerKind {
        self.behavior.trainer()
    }
}

// ---------------------------------------------------------------------------------------------
// Hardware parameters: simulated plant, virtual trainee, controller gains, safety limits
// ---------------------------------------------------------------------------------------------

/// The two-mass SEA plant, joint-side coordinates (`q`, positive = the direction positive
/// torque turns the joint: plantarflexion for the ankle, flexion for the arm).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    pub spring_stiffness_nm_per_rad: f64,
    pub motor_inertia_kgm2: f64,
    pub motor_damping_nm_s_per_rad: f64,
    pub efficiency: f64,
    pub torque_constant_nm_per_a: f64,
    pub current_limit_a: f64,
    pub current_bandwidth_hz: f64,
    pub coulomb_friction_nm: f64,
    pub stiction_nm: f64,
    pub stiction_velocity_dps: f64,
    pub backlash_deg: f64,
    pub link_inertia_kgm2: f64,
    pub link_mass_kg: f64,
    pub link_com_m: f64,
    pub link_damping_nm_s_per_rad: f64,
    /// +1 when gravity pulls the link toward +q, −1 toward −q.
    pub gravity_sign: f64,
    /// Clinical angle = offset + sign · q (deg).
    pub angle_offset_deg: f64,
    pub angle_sign: f64,
    /// Mechanical stops, clinical angle.
    pub hard_stop_min_deg: f64,
    pub hard_stop_max_deg: f64,
    pub hard_stop_stiffness_nm_per_deg: f64,
    pub angle_bits: u32,
    pub motor_angle_resolution_rad: f64,
    pub deflection_resolution_rad: f64,
    pub angle_noise_deg: f64,
    pub deflection_noise_rad: f64,
    pub current_noise_a: f64,
    /// Load-cell sensitivity (ADC counts per newton of tap force).
    pub load_cell_counts_per_n: f64,
    /// Integration sub-steps per 1 ms tick.
    pub substeps: u32,
}

/// The virtual trainee's hand.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraineeParams {
    pub hand_stiffness_nm_per_deg: f64,
    pub hand_damping_nm_per_dps: f64,
    /// Holding stiffness for tap maneuvers (the foot is held still).
    pub hold_stiffness_nm_per_deg: f64,
    /// The most torque the trainee's hand can apply (it saturates there).
    pub push_limit_nm: f64,
    /// The examiner's effort on a stretch: the hand never leads the limb by more than this
    /// torque's worth of hand stiffness (the stretch waits for the limb instead of winding up).
    pub stretch_effort_nm: f64,
    /// A stretch held up this long at the effort is an end-feel: the examiner turns back there.
    pub end_feel_ms: f64,
    pub tap_force_n: f64,
    pub weak_tap_force_n: f64,
    pub tap_duration_ms: f64,
    pub contact_force_n: f64,
}

/// Gains of the SEA torque controllers (seed 2.2C, 4.2C).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlParams {
    /// Outer torque loop: change of motor velocity per Nm of torque error.
    pub torque_kp_rad_s_per_nm: f64,
    pub torque_ki_rad_s2_per_nm: f64,
    /// The torque-loop P gain of the high-gain setting (seed table 4.4, column 4).
    pub hg_torque_kp_rad_s_per_nm: f64,
    pub hg_torque_ki_rad_s2_per_nm: f64,
    /// Middle velocity loop, motor current per rad/s of velocity error.
    pub velocity_kp_a_s_per_rad: f64,
    pub velocity_ki_a_per_rad: f64,
    pub link_velocity_filter_hz: f64,
    pub link_accel_filter_hz: f64,
    pub motor_velocity_filter_hz: f64,
    /// Low-pass on the wanted spring-torque rate fed forward as motor velocity.
    pub ff_rate_filter_hz: f64,
    /// Fraction of the ideal `τ̇d / ks` fed forward as motor velocity.
    #[serde(default = "default_one")]
    pub ff_rate_gain: f64,
    /// How far ahead the model's time-driven torque rate is taken for that feedforward, to
    /// make up for the lags on its way to the spring (the rate filter, the velocity and
    /// current loops, the computation delay); 0: the rate now.
    #[serde(default)]
    pub ff_lead_ms: f64,
    /// Low-pass on the motor reference acceleration of (4.13)'s `Im θ̈m_ref`; absent: the
    /// link acceleration filter's.
    #[serde(default)]
    pub motor_accel_filter_hz: Option<f64>,
    /// Nominal model used by (4.13) and (4.18).
    pub nominal_motor_inertia_kgm2: f64,
    pub nominal_torque_constant_nm_per_a: f64,
    pub nominal_link_inertia_kgm2: f64,
    pub nominal_link_mass_kg: f64,
    pub nominal_link_com_m: f64,
    /// (4.15): Pn = n0 / (s² + d1 s + d0).
    pub dob_nominal: [f64; 3],
    /// (4.16): Q = n0 / (s² + d1 s + d0).
    pub dob_filter: [f64; 3],
    /// Largest disturbance compensation the DOB may add.
    pub dob_limit_nm: f64,
    /// Differentiate the drive-side link angle (motor angle − spring deflection, seed 4.2C:
    /// "θF was approximated by the … encoder reading on the actuator side") instead of the
    /// joint encoder: ~40× finer, so the velocity filter can be fast (less phase lag).
    #[serde(default)]
    pub drive_side_link_velocity: bool,
    /// Also feed the rate of the muscle torque forward as motor velocity (not in (4.13); the
    /// velocity-sourced form of the same feedforward).
    #[serde(default = "default_true")]
    pub feedforward_velocity: bool,
}

fn default_one() -> f64 {
    1.0
}

fn default_true() -> bool {
    true
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyParams {
    pub torque_limit_nm: f64,
    pub slew_limit_nm_per_s: f64,
    pub stale_ticks: u32,
    pub max_angle_step_deg: f64,
    pub rom_min_deg: f64,
    pub rom_max_deg: f64,
    /// A soft bumper pushes back inside this margin of the ROM ends; beyond the ROM is a fault.
    pub bumper_margin_deg: f64,
    pub bumper_stiffness_nm_per_deg: f64,
    pub rom_fault_margin_deg: f64,
    pub clear_after_ticks: u32,
    pub overrun_us: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HwParams {
    pub plant: PlantParams,
    pub trainee: TraineeParams,
    pub control: ControlParams,
    pub safety: SafetyParams,
}

/// A named, versioned hardware set.
#[derive(Debug, Clone, PartialEq)]
pub struct HwSet {
    pub name: String,
    pub version: u32,
    pub trainer: TrainerKind,
    pub hw: HwParams,
}

// ---------------------------------------------------------------------------------------------
// Loading and validation
// ---------------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    name: String,
    version: u32,
    trainer: String,
    kind: String,
    #[serde(default)]
    description: String,
}

/// What a file holds.
#[derive(Debug, Clone, PartialEq)]
pub enum Loaded {
    Behavior(ParamSet),
    Hardware(HwSet),
}

const BUILTIN: &[(&str, &str)] = &[
    ("ankle-day1.toml", include_str!("../params/ankle-day1.toml")),
    ("ankle-day2.toml", include_str!("../params/ankle-day2.toml")),
    ("ankle-kp18.toml", include_str!("../params/ankle-kp18.toml")),
    (
        "arm-default.toml",
        include_str!("../params/arm-default.toml"),
    ),
    ("sim-ankle.toml", include_str!("../params/sim-ankle.toml")),
    ("sim-arm.toml", include_str!("../params/sim-arm.toml")),
];

/// Parses and validates one parameter file's text; `file` names it in errors.
pub fn parse(file: &str, text: &str) -> Result<Loaded, ParamError> {
    let syntax = |e: toml::de::Error| ParamError::Syntax {
        file: file.to_string(),
        message: e.to_string().trim().replace('\n', " "),
    };
    let table: toml::Table = toml::from_str(text).map_err(syntax)?;
    let mut head_table = toml::Table::new();
    for key in ["name", "version", "trainer", "kind", "description"] {
        if let Some(v) = table.get(key) {
            head_table.insert(key.to_string(), v.clone());
        }
    }
    let head: Header = toml::Value::Table(head_table).try_into().map_err(syntax)?;
    let mut body = table;
    for key in ["name", "version", "trainer", "kind", "description"] {
        body.remove(key);
    }
    let invalid = |key: &str, reason: String| ParamError::Invalid {
        file: file.to_string(),
        key: key.to_string(),
        reason,
    };
    if head.name.is_empty() || head.name.len() > 40 || head.name.contains('@') {
        return Err(invalid(
            "name",
            "must be 1–40 characters without `@`".into(),
        ));
    }
    let trainer: TrainerKind = head
        .trainer
        .parse()
        .map_err(|e: protocol::ParseConditionError| invalid("trainer", e.0))?;
    let v = Check { file };
    match head.kind.as_str() {
        "behavior" => {
            let behavior = match trainer {
                TrainerKind::Ankle => {
                    let p: AnkleParams = toml::Value::Table(body).try_into().map_err(syntax)?;
                    v.ankle(&p)?;
                    BehaviorParams::Ankle(p)
                }
                TrainerKind::Arm => {
                    let p: ArmParams = toml::Value::Table(body).try_into().map_err(syntax)?;
                    v.arm(&p)?;
                    BehaviorParams::Arm(p)
                }
            };
            Ok(Loaded::Behavior(ParamSet {
                name: head.name,
                version: head.version,
                description: head.description,
                behavior,
            }))
        }
        "hardware" => {
            let hw: HwParams = toml::Value::Table(body).try_into().map_err(syntax)?;
            v.hw(&hw)?;
            Ok(Loaded::Hardware(HwSet {
                name: head.name,
                version: head.version,
                trainer,
                hw,
            }))
        }
        other => Err(invalid(
            "kind",
            format!("must be `behavior` or `hardware`, got `{other}`"),
        )),
    }
}

/// Reads, parses and validates a parameter file.
pub fn load_file(path: &Path) -> Result<Loaded, ParamError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ParamError::Io {
        file: file.clone(),
        message: e.to_string(),
    })?;
    parse(&file, &text)
}

/// All built-in files, parsed (they are checked by the tests, so this cannot fail at run time
/// unless the binary was built from broken files, which is reported, not panicked on).
pub fn builtin() -> Result<Vec<Loaded>, ParamError> {
    BUILTIN.iter().map(|(f, t)| parse(f, t)).collect()
}

/// A built-in behaviour set by `name` or `name@version`.
pub fn behavior_set(id: &str) -> Result<ParamSet, ParamError> {
    for l in builtin()? {
        if let Loaded::Behavior(p) = l
            && (p.name == id || p.id().as_str() == id)
        {
            return Ok(p);
        }
    }
    Err(ParamError::Unknown(id.to_string()))
}

/// The default behaviour set of a trainer (`ankle-day2`: the clinicians' revision, and
/// `arm-default`).
pub fn default_behavior(trainer: TrainerKind) -> Result<ParamSet, ParamError> {
    behavior_set(match trainer {
        TrainerKind::Ankle => "ankle-day2",
        TrainerKind::Arm => "arm-default",
    })
}

/// The built-in simulated hardware of a trainer.
pub fn sim_hardware(trainer: TrainerKind) -> Result<HwSet, ParamError> {
    let want = match trainer {
        TrainerKind::Ankle => "sim-ankle",
        TrainerKind::Arm => "sim-arm",
    };
    for l in builtin()? {
        if let Loaded::Hardware(h) = l
            && h.name == want
        {
            return Ok(h);
        }
    }
    Err(ParamError::Unknown(want.to_string()))
}

struct Check<'a> {
    file: &'a str,
}

impl Check<'_> {
    fn range(&self, key: &str, x: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
        if x.is_finite() && (lo..=hi).contains(&x) {
            Ok(())
        } else {
            Err(ParamError::Invalid {
                file: self.file.to_string(),
                key: key.to_string(),
                reason: format!("must be within [{lo}, {hi}], got {x}"),
            })
        }
    }
    fn each<const N: usize>(
        &self,
        key: &str,
        xs: &[f64; N],
        lo: f64,
        hi: f64,
    ) -> Result<(), ParamError> {
        for (i, x) in xs.iter().enumerate() {
            self.range(&format!("{key}[{i}]"), *x, lo, hi)?;
        }
        Ok(())
    }
    fn count(&self, key: &str, x: u32, lo: u32, hi: u32) -> Result<(), ParamError> {
        self.range(key, f64::from(x), f64::from(lo), f64::from(hi))
    }

    fn ankle(&self, p: &AnkleParams) -> Result<(), ParamError> {
        let c = &p.clonus;
        self.range(
            "clonus.trigger_velocity_dps",
            c.trigger_velocity_dps,
            10.0,
            2000.0,
        )?;
        self.range("clonus.trigger_torque_nm", c.trigger_torque_nm, 0.1, 17.0)?;
        self.range("clonus.sustain_torque_nm", c.sustain_torque_nm, 0.1, 17.0)?;
        self.range(
            "clonus.contact_threshold_n",
            c.contact_threshold_n,
            0.01,
            50.0,
        )?;
        self.range(
            "clonus.inversion_tolerance_deg",
            c.inversion_tolerance_deg,
            0.0,
            10.0,
        )?;
        self.range("clonus.trigger_window_ms", c.trigger_window_ms, 0.0, 1000.0)?;
        self.range(
            "clonus.kp_clonus_nm_per_deg",
            c.kp_clonus_nm_per_deg,
            0.0,
            5.0,
        )?;
        self.range(
            "clonus.kd_clonus_nm_per_dps",
            c.kd_clonus_nm_per_dps,
            0.0,
            0.5,
        )?;
        self.range(
            "clonus.kp_nonclonus_nm_per_deg",
            c.kp_nonclonus_nm_per_deg,
            0.0,
            5.0,
        )?;
        self.range(
            "clonus.kd_nonclonus_nm_per_dps",
            c.kd_nonclonus_nm_per_dps,
            0.0,
            0.5,
        )?;
        self.range("clonus.amplitude_deg", c.amplitude_deg, 0.0, 15.0)?;
        self.range("clonus.mean_deg", c.mean_deg, -30.0, 30.0)?;
        self.range("clonus.frequency_hz", c.frequency_hz, 0.5, 20.0)?;
        self.count("clonus.sustained_beats", c.sustained_beats, 1, 100)?;
        self.range(
            "clonus.beat_hysteresis_deg",
            c.beat_hysteresis_deg,
            0.01,
            10.0,
        )?;
        self.range("clonus.sustain_filter_hz", c.sustain_filter_hz, 0.1, 50.0)?;
        self.range("clonus.mode_blend_ms", c.mode_blend_ms, 0.0, 500.0)?;
        let d = &p.dtr;
        self.range("dtr.foot_inertia_kgm2", d.foot_inertia_kgm2, 0.0, 1.0)?;
        self.range("dtr.foot_mass_kg", d.foot_mass_kg, 0.0, 10.0)?;
        self.range("dtr.foot_com_m", d.foot_com_m, 0.0, 0.5)?;
        self.range("dtr.kp_nm_per_deg", d.kp_nm_per_deg, 0.0, 5.0)?;
        self.range("dtr.kd_nm_s_per_rad", d.kd_nm_s_per_rad, 0.0, 10.0)?;
        self.range("dtr.equilibrium_deg", d.equilibrium_deg, -30.0, 30.0)?;
        self.range(
            "dtr.adc_gain_n_per_count",
            d.adc_gain_n_per_count,
            1e-6,
            100.0,
        )?;
        self.range("dtr.adc_offset_n", d.adc_offset_n, -100.0, 100.0)?;
        self.range("dtr.tap_filter_hz", d.tap_filter_hz, 1.0, 400.0)?;
        self.each("dtr.tap_threshold_n", &d.tap_threshold_n, 0.5, 200.0)?;
        self.range("dtr.tap_release_n", d.tap_release_n, 0.0, 100.0)?;
        self.range("dtr.tap_angle_min_deg", d.tap_angle_min_deg, -30.0, 30.0)?;
        self.range(
            "dtr.tap_angle_max_deg",
            d.tap_angle_max_deg,
            d.tap_angle_min_deg,
            30.0,
        )?;
        self.range(
            "dtr.sweet_spot_length_mm",
            d.sweet_spot_length_mm,
            1.0,
            100.0,
        )?;
        self.range("dtr.sweet_spot_width_mm", d.sweet_spot_width_mm, 1.0, 100.0)?;
        self.range("dtr.mock_force_n", d.mock_force_n, 0.0, 200.0)?;
        self.range("dtr.mock_duration_ms", d.mock_duration_ms, 1.0, 200.0)?;
        // The delay line holds at most DelayLine::MAX samples.
        self.range("dtr.delay_ms", d.delay_ms, 0.0, 500.0)?;
        self.each("dtr.gain_nm_per_n", &d.gain_nm_per_n, 0.0, 1000.0)?;
        self.range(
            "dtr.first_order_pole_rad_s",
            d.first_order_pole_rad_s,
            0.1,
            1000.0,
        )?;
        self.range("dtr.omega_n_rad_s", d.omega_n_rad_s, 0.1, 1000.0)?;
        self.range("dtr.zeta", d.zeta, 0.05, 5.0)?;
        self.count("dtr.dtr4_clonus_beats", d.dtr4_clonus_beats, 0, 20)?;
        self.range(
            "dtr.dtr4_clonus_frequency_hz",
            d.dtr4_clonus_frequency_hz,
            0.5,
            20.0,
        )?;
        self.range(
            "dtr.dtr4_clonus_amplitude_nm",
            d.dtr4_clonus_amplitude_nm,
            0.0,
            10.0,
        )?;
        self.range(
            "dtr.dtr4_clonus_start_ms",
            d.dtr4_clonus_start_ms,
            0.0,
            3000.0,
        )?;
        self.range("dtr.tap_refractory_ms", d.tap_refractory_ms, 0.0, 10000.0)?;
        Ok(())
    }

    fn arm(&self, p: &ArmParams) -> Result<(), ParamError> {
        self.range("forearm.inertia_kgm2", p.forearm.inertia_kgm2, 0.0, 1.0)?;
        self.range("forearm.mass_kg", p.forearm.mass_kg, 0.0, 10.0)?;
        self.range("forearm.com_m", p.forearm.com_m, 0.0, 0.5)?;
        let l = &p.lead_pipe;
        self.range(
            "lead_pipe.velocity_threshold_dps",
            l.velocity_threshold_dps,
            1.0,
            1000.0,
        )?;
        self.each("lead_pipe.flexion_nm", &l.flexion_nm, 0.0, 20.0)?;
        self.each("lead_pipe.extension_nm", &l.extension_nm, 0.0, 20.0)?;
        let c = &p.cogwheel;
        self.range("cogwheel.frequency_hz", c.frequency_hz, 0.5, 30.0)?;
        self.range("cogwheel.ema_forgetting", c.ema_forgetting, 0.0, 0.999)?;
        self.each("cogwheel.scale", &c.scale, 0.0, 3.0)?;
        let s = &p.spasticity;
        self.range(
            "spasticity.pre_damping_nm_per_dps",
            s.pre_damping_nm_per_dps,
            0.0,
            1.0,
        )?;
        self.range(
            "spasticity.velocity_gate_dps",
            s.velocity_gate_dps,
            0.0,
            1000.0,
        )?;
        self.each(
            "spasticity.catch_angle_deg",
            &s.catch_angle_deg,
            45.0,
            150.0,
        )?;
        self.each("spasticity.h_nm_per_rad_s", &s.h_nm_per_rad_s, 0.0, 20.0)?;
        self.each("spasticity.q", &s.q, 0.0, 1.0)?;
        self.each("spasticity.rom_deg", &s.rom_deg, 45.0, 150.0)?;
        self.each("spasticity.d_deg", &s.d_deg, 0.1, 200.0)?;
        self.each(
            "spasticity.k_post_nm_per_deg",
            &s.k_post_nm_per_deg,
            0.0,
            2.0,
        )?;
        self.range(
            "spasticity.b_post_nm_per_dps",
            s.b_post_nm_per_dps,
            0.0,
            1.0,
        )?;
        self.range("spasticity.k_rom_nm_per_deg", s.k_rom_nm_per_deg, 0.0, 5.0)?;
        self.range("spasticity.b_rom_nm_per_dps", s.b_rom_nm_per_dps, 0.0, 1.0)?;
        self.range("spasticity.beta_per_s", s.beta_per_s, 0.1, 10000.0)?;
        self.range(
            "spasticity.motion_start_dps",
            s.motion_start_dps,
            0.0,
            200.0,
        )?;
        self.range("spasticity.reversal_dps", s.reversal_dps, 0.0, 500.0)?;
        self.range("spasticity.reversal_deg", s.reversal_deg, 0.0, 45.0)?;
        for e in s.edge_ms {
            self.range("spasticity.edge_ms", e, 0.0, 200.0)?;
        }
        self.range("spasticity.mirror_sum_deg", s.mirror_sum_deg, 90.0, 300.0)?;
        for i in 0..4 {
            if s.catch_angle_deg[i] > s.rom_deg[i] {
                return Err(ParamError::Invalid {
                    file: self.file.into(),
                    key: format!("spasticity.catch_angle_deg[{i}]"),
                    reason: format!("must not exceed spasticity.rom_deg[{i}]"),
                });
            }
        }
        Ok(())
    }

    fn hw(&self, h: &HwParams) -> Result<(), ParamError> {
        let p = &h.plant;
        self.range(
            "plant.spring_stiffness_nm_per_rad",
            p.spring_stiffness_nm_per_rad,
            1.0,
            1e5,
        )?;
        self.range("plant.motor_inertia_kgm2", p.motor_inertia_kgm2, 1e-6, 10.0)?;
        self.range(
            "plant.motor_damping_nm_s_per_rad",
            p.motor_damping_nm_s_per_rad,
            0.0,
            100.0,
        )?;
        self.range("plant.efficiency", p.efficiency, 0.1, 1.0)?;
        self.range(
            "plant.torque_constant_nm_per_a",
            p.torque_constant_nm_per_a,
            1e-3,
            100.0,
        )?;
        self.range("plant.current_limit_a", p.current_limit_a, 0.01, 200.0)?;
        self.range(
            "plant.current_bandwidth_hz",
            p.current_bandwidth_hz,
            1.0,
            5000.0,
        )?;
        self.range(
            "plant.coulomb_friction_nm",
            p.coulomb_friction_nm,
            0.0,
            20.0,
        )?;
        self.range("plant.stiction_nm", p.stiction_nm, 0.0, 20.0)?;
        self.range(
            "plant.stiction_velocity_dps",
            p.stiction_velocity_dps,
            1e-3,
            100.0,
        )?;
        self.range("plant.backlash_deg", p.backlash_deg, 0.0, 5.0)?;
        self.range("plant.link_inertia_kgm2", p.link_inertia_kgm2, 1e-4, 10.0)?;
        self.range("plant.link_mass_kg", p.link_mass_kg, 0.0, 20.0)?;
        self.range("plant.link_com_m", p.link_com_m, 0.0, 1.0)?;
        self.range(
            "plant.link_damping_nm_s_per_rad",
            p.link_damping_nm_s_per_rad,
            0.0,
            10.0,
        )?;
        self.range("plant.gravity_sign", p.gravity_sign, -1.0, 1.0)?;
        self.range("plant.angle_offset_deg", p.angle_offset_deg, -360.0, 360.0)?;
        if p.angle_sign != 1.0 && p.angle_sign != -1.0 {
            return Err(ParamError::Invalid {
                file: self.file.into(),
                key: "plant.angle_sign".into(),
                reason: format!("must be 1 or -1, got {}", p.angle_sign),
            });
        }
        self.range(
            "plant.hard_stop_min_deg",
            p.hard_stop_min_deg,
            -180.0,
            180.0,
        )?;
        self.range(
            "plant.hard_stop_max_deg",
            p.hard_stop_max_deg,
            p.hard_stop_min_deg,
            180.0,
        )?;
        self.range(
            "plant.hard_stop_stiffness_nm_per_deg",
            p.hard_stop_stiffness_nm_per_deg,
            0.0,
            1e3,
        )?;
        self.count("plant.angle_bits", p.angle_bits, 8, 24)?;
        self.range(
            "plant.motor_angle_resolution_rad",
            p.motor_angle_resolution_rad,
            0.0,
            0.1,
        )?;
        self.range(
            "plant.deflection_resolution_rad",
            p.deflection_resolution_rad,
            0.0,
            0.1,
        )?;
        self.range("plant.angle_noise_deg", p.angle_noise_deg, 0.0, 5.0)?;
        self.range(
            "plant.deflection_noise_rad",
            p.deflection_noise_rad,
            0.0,
            0.1,
        )?;
        self.range("plant.current_noise_a", p.current_noise_a, 0.0, 10.0)?;
        self.range(
            "plant.load_cell_counts_per_n",
            p.load_cell_counts_per_n,
            0.0,
            1e4,
        )?;
        self.count("plant.substeps", p.substeps, 1, 100)?;
        let t = &h.trainee;
        self.range(
            "trainee.hand_stiffness_nm_per_deg",
            t.hand_stiffness_nm_per_deg,
            0.0,
            50.0,
        )?;
        self.range(
            "trainee.hand_damping_nm_per_dps",
            t.hand_damping_nm_per_dps,
            0.0,
            5.0,
        )?;
        self.range(
            "trainee.hold_stiffness_nm_per_deg",
            t.hold_stiffness_nm_per_deg,
            0.0,
            50.0,
        )?;
        self.range("trainee.push_limit_nm", t.push_limit_nm, 0.0, 100.0)?;
        self.range(
            "trainee.stretch_effort_nm",
            t.stretch_effort_nm,
            0.0,
            t.push_limit_nm,
        )?;
        self.range("trainee.end_feel_ms", t.end_feel_ms, 1.0, 5000.0)?;
        self.range("trainee.tap_force_n", t.tap_force_n, 0.0, 500.0)?;
        self.range("trainee.weak_tap_force_n", t.weak_tap_force_n, 0.0, 500.0)?;
        self.range("trainee.tap_duration_ms", t.tap_duration_ms, 1.0, 100.0)?;
        self.range("trainee.contact_force_n", t.contact_force_n, 0.0, 100.0)?;
        let c = &h.control;
        self.range(
            "control.torque_kp_rad_s_per_nm",
            c.torque_kp_rad_s_per_nm,
            0.0,
            100.0,
        )?;
        self.range(
            "control.torque_ki_rad_s2_per_nm",
            c.torque_ki_rad_s2_per_nm,
            0.0,
            1e4,
        )?;
        self.range(
            "control.hg_torque_kp_rad_s_per_nm",
            c.hg_torque_kp_rad_s_per_nm,
            0.0,
            100.0,
        )?;
        self.range(
            "control.hg_torque_ki_rad_s2_per_nm",
            c.hg_torque_ki_rad_s2_per_nm,
            0.0,
            1e4,
        )?;
        self.range(
            "control.velocity_kp_a_s_per_rad",
            c.velocity_kp_a_s_per_rad,
            0.0,
            1e3,
        )?;
        self.range(
            "control.velocity_ki_a_per_rad",
            c.velocity_ki_a_per_rad,
            0.0,
            1e5,
        )?;
        self.range(
            "control.link_velocity_filter_hz",
            c.link_velocity_filter_hz,
            1.0,
            400.0,
        )?;
        self.range(
            "control.link_accel_filter_hz",
            c.link_accel_filter_hz,
            1.0,
            400.0,
        )?;
        self.range(
            "control.motor_velocity_filter_hz",
            c.motor_velocity_filter_hz,
            1.0,
            400.0,
        )?;
        self.range("control.ff_rate_filter_hz", c.ff_rate_filter_hz, 1.0, 400.0)?;
        self.range("control.ff_rate_gain", c.ff_rate_gain, 0.0, 2.0)?;
        self.range("control.ff_lead_ms", c.ff_lead_ms, 0.0, 50.0)?;
        if let Some(hz) = c.motor_accel_filter_hz {
            self.range("control.motor_accel_filter_hz", hz, 1.0, 400.0)?;
        }
        self.range(
            "control.nominal_motor_inertia_kgm2",
            c.nominal_motor_inertia_kgm2,
            0.0,
            10.0,
        )?;
        self.range(
            "control.nominal_torque_constant_nm_per_a",
            c.nominal_torque_constant_nm_per_a,
            1e-3,
            100.0,
        )?;
        self.range(
            "control.nominal_link_inertia_kgm2",
            c.nominal_link_inertia_kgm2,
            0.0,
            10.0,
        )?;
        self.range(
            "control.nominal_link_mass_kg",
            c.nominal_link_mass_kg,
            0.0,
            20.0,
        )?;
        self.range("control.nominal_link_com_m", c.nominal_link_com_m, 0.0, 1.0)?;
        self.each("control.dob_nominal", &c.dob_nominal, 1e-3, 1e6)?;
        self.each("control.dob_filter", &c.dob_filter, 1e-3, 1e6)?;
        self.range("control.dob_limit_nm", c.dob_limit_nm, 0.0, 100.0)?;
        let s = &h.safety;
        self.range("safety.torque_limit_nm", s.torque_limit_nm, 0.0, 100.0)?;
        self.range(
            "safety.slew_limit_nm_per_s",
            s.slew_limit_nm_per_s,
            1.0,
            1e6,
        )?;
        self.count("safety.stale_ticks", s.stale_ticks, 1, 1000)?;
        self.range(
            "safety.max_angle_step_deg",
            s.max_angle_step_deg,
            0.01,
            90.0,
        )?;
        self.range("safety.rom_min_deg", s.rom_min_deg, -180.0, 180.0)?;
        self.range("safety.rom_max_deg", s.rom_max_deg, s.rom_min_deg, 180.0)?;
        self.range("safety.bumper_margin_deg", s.bumper_margin_deg, 0.0, 30.0)?;
        self.range(
            "safety.bumper_stiffness_nm_per_deg",
            s.bumper_stiffness_nm_per_deg,
            0.0,
            50.0,
        )?;
        self.range(
            "safety.rom_fault_margin_deg",
            s.rom_fault_margin_deg,
            0.0,
            60.0,
        )?;
        self.count("safety.clear_after_ticks", s.clear_after_ticks, 1, 100_000)?;
        self.range("safety.overrun_us", s.overrun_us, 10.0, 1e6)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_file_loads() {
        let all = builtin().unwrap();
        assert_eq!(all.len(), BUILTIN.len());
        let d1 = behavior_set("ankle-day1@1").unwrap();
        let d2 = behavior_set("ankle-day2").unwrap();
        let (BehaviorParams::Ankle(a1), BehaviorParams::Ankle(a2)) = (d1.behavior, d2.behavior)
        else {
            panic!("ankle sets must hold ankle parameters");
        };
        // Day 2 lowered both the sustaining torque and the amplitude (seed 2.4).
        assert!(a2.clonus.sustain_torque_nm < a1.clonus.sustain_torque_nm);
        assert!(a2.clonus.amplitude_deg < a1.clonus.amplitude_deg);
        assert!(sim_hardware(TrainerKind::Arm).is_ok());
        assert!(sim_hardware(TrainerKind::Ankle).is_ok());
    }

    fn check_error(edit: (&str, &str), expected_key: &str) {
        check_error_in(BUILTIN[0].0, edit, expected_key);
    }

    /// Edits the built-in file `name` and expects the parse to fail naming `expected_key`.
    fn check_error_in(name: &str, edit: (&str, &str), expected_key: &str) {
        let file = BUILTIN.iter().find(|(n, _)| *n == name).unwrap().1;
        let text = file.replace(edit.0, edit.1);
        assert_ne!(text, file, "the edit must change the file");
        let err = parse("test.toml", &text).unwrap_err();
        assert!(
            err.to_string().contains(expected_key),
            "`{err}` should name `{expected_key}`"
        );
    }

    #[test]
    fn bad_files_name_the_key_at_fault() {
        check_error(
            ("frequency_hz = 6.0", "frequency_hz = 40.0"),
            "clonus.frequency_hz",
        );
        check_error(
            ("frequency_hz = 6.0", "frequency_hz = nan"),
            "clonus.frequency_hz",
        );
        check_error(("mean_deg =", "mean_degrees ="), "mean_degrees");
        check_error(("trainer = \"ankle\"", "trainer = \"knee\""), "trainer");
        check_error(("zeta = 0.75", "zeta = \"x\""), "zeta");
        check_error(
            ("gain_nm_per_n = [3.0392", "gain_nm_per_n = [-1.0"),
            "dtr.gain_nm_per_n[0]",
        );
        check_error_in(
            "sim-arm.toml",
            ("ff_lead_ms = 10.0", "ff_lead_ms = 80.0"),
            "control.ff_lead_ms",
        );
        check_error_in(
            "sim-arm.toml",
            (
                "motor_accel_filter_hz = 20.0",
                "motor_accel_filter_hz = 0.0",
            ),
            "control.motor_accel_filter_hz",
        );
    }
}
