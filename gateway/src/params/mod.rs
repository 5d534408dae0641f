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
//!
//! Each parameter struct names its fields once, with the range a file's value must lie in
//! (`checked_params!` in `check.rs` generates the struct and its check), in `behavior.rs`
//! (the seed's models) and `hardware.rs` (plant, trainee, controller gains, safety); `load.rs`
//! parses files and finds the built-in sets.

#[macro_use]
mod check;
mod behavior;
mod hardware;
mod load;
pub mod physical;

pub use behavior::{
    AnkleParams, ArmParams, BehaviorParams, ClonusParams, CogwheelParams, DtrParams, ForearmParams,
    LeadPipeParams, ParamSet, SpasticityParams,
};
pub use hardware::{ControlParams, HwParams, HwSet, PlantParams, SafetyParams, TraineeParams};
pub use load::{
    Loaded, behavior_set, builtin, default_behavior, load_file, parse, selected_set, sim_hardware,
};

use protocol::TrainerKind;
use std::fmt;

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
