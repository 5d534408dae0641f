//! The SocketCAN transport over a real `vcan0`: a command out, a feedback frame back.
//!
//! Needs the `vcan` module and an interface (`ip link add dev vcan0 type vcan && ip link set
//! vcan0 up`); without `vcan0` it prints why and passes without checking anything — the
//! in-process bus tests (`hw::can`) are the ones CI runs.

use gateway::hw::c620::{EscId, encode_command};
use gateway::hw::can::CanBus;
use gateway::hw::socket_can::SocketCanBus;

#[test]
fn command_and_feedback_over_vcan0() {
    if !std::path::Path::new("/sys/class/net/vcan0").exists() {
        eprintln!("SKIPPED: no vcan0 on this machine (no vcan kernel module / AF_CAN)");
        return;
    }
    let mut gw = SocketCanBus::open("vcan0").expect("open vcan0");
    let mut dev = SocketCanBus::open("vcan0").expect("open vcan0 again");
    let cmd = encode_command(EscId::new(1).unwrap(), 3.0);
    gw.send(&cmd).unwrap();
    let mut got = None;
    for _ in 0..1000 {
        if let Some(f) = dev.recv().unwrap() {
            got = Some(f);
            break;
        }
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    let got = got.expect("the second socket sees the command");
    assert_eq!(got.standard_id(), Some(0x200));
    assert_eq!(got.payload(), &cmd.data);
}
