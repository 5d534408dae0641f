//! Canvas plotting of live haptic traces.
//!
//! The pure parts — the sliding window ([`ring`]), min/max decimation per pixel column
//! ([`decimate`]), axis ranges ([`scale`]), the technique guides ([`guides`]) and frame
//! timing ([`stats`]) — are plain Rust with host unit tests. [`canvas`] turns them into
//! `CanvasRenderingContext2d` calls; it runs once per animation frame and allocates nothing
//! after its first frame.

pub mod canvas;
pub mod decimate;
pub mod guides;
pub mod ring;
pub mod scale;
pub mod stats;

/// 10 s at 1 kHz: the live view's window, per channel.
pub const WINDOW_TICKS: usize = 10_000;
/// Ticks per second (1 ms per tick).
pub const TICKS_PER_S: f64 = 1000.0;
