//! The DJI C620 ESC's CAN protocol (CAN 2.0A, 1 Mbit/s), as a pure codec: no I/O, no clock,
//! no allocation.
//!
//! - Command: frame `0x200` carries the currents of ESCs 1–4, `0x1FF` those of ESCs 5–8; four
//!   big-endian `i16`, ±16384 ↔ ±20 A, slot `(id − 1) % 4`.
//! - Feedback: ESC `id` sends frame `0x200 + id`: bytes 0–1 rotor angle 0‥8191 per rotor turn
//!   (before the 3591/187 gearbox), 2–3 speed in rpm (signed), 4–5 torque current (same scale
//!   as the command), 6 temperature in °C, 7 unused.
//!
//! **Invariant:** the only identifiers this module can produce are `0x200` and `0x1FF`: a
//! [`CommandFrame`]'s identifier is a [`CommandGroup`], so the ID-setting frame `0x700` (which
//! re-addresses ESCs) cannot be represented, let alone sent.

/// Rotor-encoder counts per rotor turn.
pub const ROTOR_COUNTS_PER_TURN: i64 = 8192;
/// Command / torque-current counts at full scale.
pub const CURRENT_FULL_SCALE_COUNTS: f64 = 16384.0;
/// Current at full scale.
pub const CURRENT_FULL_SCALE_A: f64 = 20.0;
/// The M3508's planetary gearbox, rotor turns per output turn (a hardware-file default, so it
/// is defined beside the file's other defaults).
pub use crate::params::physical::M3508_GEAR_RATIO;

/// An ESC's identifier, 1‥8 (its LED blinks this many times).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct EscId(u8);

#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum C620Error {
    #[error("ESC id {0} is outside 1..=8")]
    BadEscId(u8),
    #[error("frame 0x{0:03x} is not C620 feedback (0x201..=0x208)")]
    NotFeedback(u16),
    #[error("C620 feedback has {0} bytes, wants 8")]
    BadLength(u8),
    #[error("rotor angle {0} is outside 0..=8191")]
    BadAngle(u16),
}

impl EscId {
    pub fn new(id: u8) -> Result<Self, C620Error> {
        if (1..=8).contains(&id) {
            Ok(Self(id))
        } else {
            Err(C620Error::BadEscId(id))
        }
    }
    pub fn get(self) -> u8 {
        self.0
    }
    /// The command frame that carries this ESC's current.
    pub fn group(self) -> CommandGroup {
        if self.0 <= 4 {
            CommandGroup::Esc1To4
        } else {
            CommandGroup::Esc5To8
        }
    }
    /// Its slot (0‥3) in that frame.
    pub fn slot(self) -> usize {
        usize::from((self.0 - 1) % 4)
    }
    /// The identifier of its feedback frame.
    pub fn feedback_id(self) -> u16 {
        0x200 + u16::from(self.0)
    }
}

/// The two command frames; nothing else can be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandGroup {
    /// `0x200`: ESCs 1–4.
    Esc1To4,
    /// `0x1FF`: ESCs 5–8.
    Esc5To8,
}

impl CommandGroup {
    pub fn can_id(self) -> u16 {
        match self {
            CommandGroup::Esc1To4 => 0x200,
            CommandGroup::Esc5To8 => 0x1FF,
        }
    }
}

/// A current command frame, ready for the bus (always 8 data bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandFrame {
    pub group: CommandGroup,
    pub data: [u8; 8],
}

impl CommandFrame {
    pub fn can_id(&self) -> u16 {
        self.group.can_id()
    }
}

/// Amps → command counts, rounded, saturated at ±16384.
pub fn current_to_counts(current_a: f64) -> i16 {
    if !current_a.is_finite() {
        return 0;
    }
    let c = (current_a * CURRENT_FULL_SCALE_COUNTS / CURRENT_FULL_SCALE_A).round();
    c.clamp(-CURRENT_FULL_SCALE_COUNTS, CURRENT_FULL_SCALE_COUNTS) as i16
}

/// Command / torque-current counts → amps.
pub fn counts_to_current_a(counts: i16) -> f64 {
    f64::from(counts) * CURRENT_FULL_SCALE_A / CURRENT_FULL_SCALE_COUNTS
}

/// A frame commanding `current_a` to one ESC and zero to the other three of its group. A
/// non-finite current is sent as zero.
pub fn encode_command(esc: EscId, current_a: f64) -> CommandFrame {
    let mut currents = [0i16; 4];
    currents[esc.slot()] = current_to_counts(current_a);
    encode_group(esc.group(), currents)
}

/// A frame commanding all four ESCs of a group (counts, slot order).
pub fn encode_group(group: CommandGroup, counts: [i16; 4]) -> CommandFrame {
    let mut data = [0u8; 8];
    for (i, c) in counts.iter().enumerate() {
        data[2 * i..2 * i + 2].copy_from_slice(&c.to_be_bytes());
    }
    CommandFrame { group, data }
}

/// Decodes a command frame's currents (the virtual C620's side). `None` unless `can_id` is
/// `0x200` or `0x1FF` and there are 8 bytes.
pub fn decode_command(can_id: u16, data: &[u8]) -> Option<(CommandGroup, [i16; 4])> {
    let group = match can_id {
        0x200 => CommandGroup::Esc1To4,
        0x1FF => CommandGroup::Esc5To8,
        _ => return None,
    };
    let d: &[u8; 8] = data.try_into().ok()?;
    let mut counts = [0i16; 4];
    for (i, c) in counts.iter_mut().enumerate() {
        *c = i16::from_be_bytes([d[2 * i], d[2 * i + 1]]);
    }
    Some((group, counts))
}

/// One feedback frame, as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Feedback {
    pub esc: EscId,
    /// 0‥8191 per rotor turn.
    pub rotor_angle_counts: u16,
    pub speed_rpm: i16,
    pub torque_current_counts: i16,
    pub temperature_c: u8,
}

impl Feedback {
    pub fn torque_current_a(&self) -> f64 {
        counts_to_current_a(self.torque_current_counts)
    }
}

/// Decodes a feedback frame; every refusal is typed, nothing panics.
pub fn decode_feedback(can_id: u16, data: &[u8]) -> Result<Feedback, C620Error> {
    if !(0x201..=0x208).contains(&can_id) {
        return Err(C620Error::NotFeedback(can_id));
    }
    let d: &[u8; 8] = data
        .try_into()
        .map_err(|_| C620Error::BadLength(data.len().min(255) as u8))?;
    let angle = u16::from_be_bytes([d[0], d[1]]);
    if i64::from(angle) >= ROTOR_COUNTS_PER_TURN {
        return Err(C620Error::BadAngle(angle));
    }
    Ok(Feedback {
        esc: EscId((can_id - 0x200) as u8),
        rotor_angle_counts: angle,
        speed_rpm: i16::from_be_bytes([d[2], d[3]]),
        torque_current_counts: i16::from_be_bytes([d[4], d[5]]),
        temperature_c: d[6],
    })
}

/// Encodes a feedback frame (the virtual C620's side): `(can_id, data)`.
pub fn encode_feedback(f: &Feedback) -> (u16, [u8; 8]) {
    let mut d = [0u8; 8];
    d[0..2].copy_from_slice(&(f.rotor_angle_counts % 8192).to_be_bytes());
    d[2..4].copy_from_slice(&f.speed_rpm.to_be_bytes());
    d[4..6].copy_from_slice(&f.torque_current_counts.to_be_bytes());
    d[6] = f.temperature_c;
    (f.esc.feedback_id(), d)
}

/// Multi-turn unwrap of the rotor angle: the shortest way round between two readings, so the
/// rotor must turn less than half a turn between two frames (4096 counts per ms = 30 000 rpm;
/// the M3508 tops out near 9 000).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Unwrap {
    last_counts: Option<u16>,
    total_counts: i64,
}

impl Unwrap {
    /// Feeds one reading; returns the unwrapped angle in counts since the first reading's
    /// zero: the first reading counts from its raw value.
    pub fn update(&mut self, counts: u16) -> i64 {
        let c = i64::from(counts % 8192);
        match self.last_counts {
            None => self.total_counts = c,
            Some(last) => {
                let mut d = c - i64::from(last);
                if d > ROTOR_COUNTS_PER_TURN / 2 {
                    d -= ROTOR_COUNTS_PER_TURN;
                } else if d < -ROTOR_COUNTS_PER_TURN / 2 {
                    d += ROTOR_COUNTS_PER_TURN;
                }
                self.total_counts += d;
            }
        }
        self.last_counts = Some(counts % 8192);
        self.total_counts
    }
    pub fn total_counts(&self) -> i64 {
        self.total_counts
    }
    /// Rotor angle in radians (unwrapped, before the gearbox).
    pub fn rotor_rad(&self) -> f64 {
        self.total_counts as f64 * std::f64::consts::TAU / ROTOR_COUNTS_PER_TURN as f64
    }
}

/// One ESC as the gateway tracks it: the unwrapped rotor angle and the age of its feedback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EscState {
    pub esc: EscId,
    unwrap: Unwrap,
    last: Option<Feedback>,
    /// Ticks since the last feedback frame (saturating).
    age_ticks: u32,
    fresh: bool,
}

impl EscState {
    pub fn new(esc: EscId) -> Self {
        Self {
            esc,
            unwrap: Unwrap::default(),
            last: None,
            age_ticks: u32::MAX,
            fresh: false,
        }
    }
    /// Takes one frame if it is this ESC's feedback; `Ok(false)` for another id's.
    pub fn accept(&mut self, can_id: u16, data: &[u8]) -> Result<bool, C620Error> {
        if can_id != self.esc.feedback_id() {
            return Ok(false);
        }
        let f = decode_feedback(can_id, data)?;
        self.unwrap.update(f.rotor_angle_counts);
        self.last = Some(f);
        self.age_ticks = 0;
        self.fresh = true;
        Ok(true)
    }
    /// Ends a tick: ages the feedback if no frame came. Returns whether one came.
    pub fn end_tick(&mut self) -> bool {
        let fresh = self.fresh;
        self.fresh = false;
        if !fresh {
            self.age_ticks = self.age_ticks.saturating_add(1);
        }
        fresh
    }
    /// Ticks since the last feedback (`u32::MAX` before the first).
    pub fn age_ticks(&self) -> u32 {
        self.age_ticks
    }
    /// True when no feedback came in the last `timeout_ticks` ticks (or ever).
    pub fn is_stale(&self, timeout_ticks: u32) -> bool {
        self.age_ticks > timeout_ticks
    }
    pub fn last(&self) -> Option<Feedback> {
        self.last
    }
    pub fn rotor_rad(&self) -> f64 {
        self.unwrap.rotor_rad()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn esc(id: u8) -> EscId {
        EscId::new(id).unwrap()
    }

    /// A recorded frame as `candump` prints it: `ID#HEX`.
    fn frame(s: &str) -> (u16, Vec<u8>) {
        let (id, hex) = s.split_once('#').unwrap();
        let id = u16::from_str_radix(id, 16).unwrap();
        let bytes = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
            .collect();
        (id, bytes)
    }

    fn check_command(id: u8, current_a: f64, want: &str) {
        let f = encode_command(esc(id), current_a);
        let (wid, wdata) = frame(want);
        assert_eq!(
            (f.can_id(), f.data.to_vec()),
            (wid, wdata),
            "{id} {current_a}"
        );
    }

    #[test]
    fn commands_from_byte_strings() {
        check_command(1, 0.0, "200#0000000000000000");
        check_command(1, 20.0, "200#4000000000000000");
        check_command(1, -20.0, "200#C000000000000000");
        check_command(2, 1.0, "200#0000033300000000"); // 819.2 counts round to 819
        check_command(4, -1.5, "200#000000000000FB33");
        check_command(5, 5.0, "1FF#1000000000000000");
        check_command(8, 99.0, "1FF#0000000000004000"); // saturates at +16384
        check_command(3, f64::NAN, "200#0000000000000000");
    }

    #[test]
    fn every_esc_command_is_0x200_or_0x1ff() {
        for id in 1..=8 {
            for a in [-30.0, -1.0, 0.0, 1.0, 30.0] {
                let id = encode_command(esc(id), a).can_id();
                assert!(id == 0x200 || id == 0x1FF, "{id:#x}");
                assert_ne!(id, 0x700);
            }
        }
        assert_eq!(EscId::new(0), Err(C620Error::BadEscId(0)));
        assert_eq!(EscId::new(9), Err(C620Error::BadEscId(9)));
    }

    #[test]
    fn command_round_trip() {
        let f = encode_group(CommandGroup::Esc5To8, [1, -2, 16384, -16384]);
        assert_eq!(
            decode_command(0x1FF, &f.data),
            Some((CommandGroup::Esc5To8, [1, -2, 16384, -16384]))
        );
        assert_eq!(decode_command(0x700, &f.data), None);
        assert_eq!(decode_command(0x200, &f.data[..7]), None);
    }

    fn check_feedback(s: &str, want: Result<(u8, u16, i16, i16, u8), C620Error>) {
        let (id, data) = frame(s);
        let got = decode_feedback(id, &data).map(|f| {
            (
                f.esc.get(),
                f.rotor_angle_counts,
                f.speed_rpm,
                f.torque_current_counts,
                f.temperature_c,
            )
        });
        assert_eq!(got, want, "{s}");
    }

    #[test]
    fn feedback_from_byte_strings() {
        check_feedback("201#1FFF01F40334200000", Err(C620Error::BadLength(9)));
        check_feedback("201#1FFF01F403342000", Ok((1, 8191, 500, 820, 32)));
        // Negative speed and current: two's complement, big-endian.
        check_feedback("202#0000FE0CFCCC2D00", Ok((2, 0, -500, -820, 45)));
        check_feedback("208#0FA0800080007F00", Ok((8, 4000, -32768, -32768, 127)));
        check_feedback("201#2000000000000000", Err(C620Error::BadAngle(8192)));
        check_feedback("200#0000000000000000", Err(C620Error::NotFeedback(0x200)));
        check_feedback("209#0000000000000000", Err(C620Error::NotFeedback(0x209)));
        check_feedback("203#00000000", Err(C620Error::BadLength(4)));
        assert!((counts_to_current_a(-820) - (-1.000_976_5)).abs() < 1e-6);
    }

    #[test]
    fn feedback_round_trip() {
        let f = Feedback {
            esc: esc(3),
            rotor_angle_counts: 8191,
            speed_rpm: -9000,
            torque_current_counts: -16384,
            temperature_c: 200,
        };
        let (id, d) = encode_feedback(&f);
        assert_eq!(id, 0x203);
        assert_eq!(decode_feedback(id, &d), Ok(f));
    }

    /// Over 100 turns forwards then backwards, stepping through 8191 → 0 and 0 → 8191 every
    /// turn, in steps that are not a divisor of a turn.
    #[test]
    fn unwrap_over_100_turns_both_ways() {
        let step = 1000i64; // ~44 ° a frame
        let mut u = Unwrap::default();
        let start = 8000i64;
        u.update(start as u16);
        let mut truth = start;
        let n = 100 * ROTOR_COUNTS_PER_TURN / step + 1;
        for _ in 0..n {
            truth += step;
            let got = u.update(truth.rem_euclid(8192) as u16);
            assert_eq!(got, truth);
        }
        assert!(u.total_counts() - start >= 100 * ROTOR_COUNTS_PER_TURN);
        for _ in 0..2 * n {
            truth -= step;
            assert_eq!(u.update(truth.rem_euclid(8192) as u16), truth);
        }
        assert!(truth - start <= -100 * ROTOR_COUNTS_PER_TURN);
        let turns = u.rotor_rad() / std::f64::consts::TAU;
        assert!((turns - truth as f64 / 8192.0).abs() < 1e-9);
    }

    #[test]
    fn unwrap_recorded_wraps() {
        // Byte strings of a rotor crossing 8191 → 0 forwards (positive speed) and back.
        let mut s = EscState::new(esc(1));
        let frames = [
            ("201#1FF003E800000000", 8176),
            ("201#000503E800000000", 8192 + 5),
            ("201#001A03E800000000", 8192 + 26),
            ("201#1FF0FC1800000000", 8176),
            ("201#1FA0FC1800000000", 8096),
        ];
        for (f, want) in frames {
            let (id, d) = frame(f);
            assert_eq!(s.accept(id, &d), Ok(true));
            assert_eq!(s.unwrap.total_counts(), want, "{f}");
        }
    }

    #[test]
    fn staleness_per_id() {
        let mut s = EscState::new(esc(2));
        assert!(s.is_stale(3), "stale before any feedback");
        let (id, d) = frame("202#0000000000001E00");
        assert_eq!(s.accept(id, &d), Ok(true));
        // Another ESC's frame does not refresh this one.
        let (id1, d1) = frame("201#0000000000001E00");
        assert_eq!(s.accept(id1, &d1), Ok(false));
        assert!(s.end_tick());
        for k in 1..=3 {
            assert!(!s.end_tick());
            assert_eq!(s.age_ticks(), k);
            assert!(!s.is_stale(3));
        }
        assert!(!s.end_tick());
        assert!(s.is_stale(3));
        assert_eq!(s.last().unwrap().temperature_c, 30);
    }
}
