//! The loop thread's standing with the OS: timer slack, SCHED_FIFO and mlockall when
//! permitted, a short EEVDF slice when not.

#![allow(unsafe_code)] // libc scheduling calls; each has its SAFETY comment.

/// Asks the kernel not to coalesce the calling thread's wake-ups (timer slack 1 ns; the
/// default slack of a normal thread is 50 µs).
pub(crate) fn set_timer_slack() {
    // SAFETY: prctl with PR_SET_TIMERSLACK takes a plain integer.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
    }
}

/// Tries SCHED_FIFO and mlockall (after [`set_timer_slack`]); returns whether SCHED_FIFO was
/// granted and the warnings for what was not permitted.
pub(crate) fn elevate() -> (bool, Vec<String>) {
    let mut warnings = vec![];
    // SAFETY: plain syscall with valid arguments.
    let locked = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0;
    if !locked {
        warnings.push(format!(
            "mlockall not permitted ({}); pages may fault in the loop",
            std::io::Error::last_os_error()
        ));
    }
    let (fifo, w) = elevate_at(LOOP_PRIORITY);
    warnings.extend(w);
    (fifo, warnings)
}

/// The loop's SCHED_FIFO priority.
const LOOP_PRIORITY: i32 = 80;

/// The priority of a thread that feeds the loop (the sensor board's reader): below the loop,
/// so that the loop preempts it, above everything else, so that a busy machine does not hold
/// the packets the loop waits for.
const FEEDER_PRIORITY: i32 = LOOP_PRIORITY - 1;

/// Timer slack and SCHED_FIFO at `priority` for the calling thread (memory locking is the
/// loop's, process-wide).
fn elevate_at(priority: i32) -> (bool, Vec<String>) {
    let mut warnings = vec![];
    set_timer_slack();
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is valid for the call; pid 0 is the calling thread.
    let fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    if !fifo {
        warnings.push(format!(
            "SCHED_FIFO not permitted ({}); running at normal priority",
            std::io::Error::last_os_error()
        ));
    }
    (fifo, warnings)
}

/// The fair scheduler's slice the loop asks for without privileges (EEVDF, Linux ≥ 6.12): a
/// short slice gives the thread an early virtual deadline, so its wake-ups preempt CPU-bound
/// neighbours instead of queueing behind them.
const SHORT_SLICE_NS: u64 = 100_000;

/// Asks for a short EEVDF slice for the calling thread (SCHED_OTHER, nice unchanged); needs no
/// privilege. Returns a warning when the kernel refuses (older kernels ignore the field).
pub(crate) fn request_short_slice() -> Option<String> {
    // SAFETY: getpriority on the calling thread with valid arguments.
    let nice = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
    let attr = libc::sched_attr {
        size: std::mem::size_of::<libc::sched_attr>() as u32,
        sched_policy: libc::SCHED_OTHER as u32,
        sched_flags: 0,
        sched_nice: nice,
        sched_priority: 0,
        sched_runtime: SHORT_SLICE_NS,
        sched_deadline: 0,
        sched_period: 0,
    };
    // SAFETY: `attr` is a valid, fully initialised sched_attr of the size it declares; pid 0
    // is the calling thread.
    let r = unsafe {
        libc::syscall(
            libc::SYS_sched_setattr,
            0 as libc::pid_t,
            &attr as *const libc::sched_attr,
            0 as libc::c_uint,
        )
    };
    (r != 0).then(|| {
        format!(
            "short scheduler slice not granted ({})",
            std::io::Error::last_os_error()
        )
    })
}

/// Makes a file-size limit (`ulimit -f`) a write error instead of death by SIGXFSZ: the spool
/// then reports it, the running trial stops with a fault event and the loop holding a limb
/// keeps its torque control (process-wide; the gateway's `run` calls it first).
pub fn survive_file_size_limit() {
    // SAFETY: SIG_IGN for SIGXFSZ installs no handler code; it only changes the disposition.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// Gives the calling thread the rt loop's standing (timer slack, SCHED_FIFO and mlockall when
/// permitted; else a short fair-scheduler slice): for a thread that must keep a 1 kHz pace
/// beside the loop, as the virtual trainer's devices do. Returns the warnings.
pub(crate) fn elevate_current_thread() -> Vec<String> {
    let (fifo, mut warnings) = elevate();
    if !fifo {
        warnings.extend(request_short_slice());
    }
    warnings
}

/// The standing of a thread that feeds the loop and blocks between its inputs: SCHED_FIFO
/// just below the loop when permitted, else a short fair-scheduler slice. Returns the
/// warnings.
pub(crate) fn elevate_feeder_thread() -> Vec<String> {
    let (fifo, mut warnings) = elevate_at(FEEDER_PRIORITY);
    if !fifo {
        warnings.extend(request_short_slice());
    }
    warnings
}
