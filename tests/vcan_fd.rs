//! CAN FD over a real kernel: `SocketCan` on an FD vcan and a classic one, beside candump.
//! Run by scripts/vcan-test (local vcan, or a VM); without a bus the test skips, except under
//! `CI=true`, where it fails.

mod common;

use common::vcan::{bus, candump_to, rt, temp, OwnVcan};
use launchbench::can::Frame;
use launchbench::shell::socketcan::SocketCan;
use launchbench::shell::transport::{FrameSink, FrameSource};
use std::time::Duration;

/// The next frame on `s`, within 5 s.
async fn recv(s: &mut SocketCan) -> launchbench::can::TimedFrame {
    tokio::time::timeout(Duration::from_secs(5), s.recv())
        .await
        .expect("frame within 5 s")
        .unwrap()
        .unwrap()
}

/// CAN FD over a real kernel: FD frames of every length (standard and extended, with and
/// without the bit rate switch) and classic ones cross an FD vcan through `SocketCan` both
/// ways; a classic socket on it sees only the classic ones and refuses to send FD; candump -L
/// logs them as `##` lines that read back to the same frames at the same microsecond; and on a
/// classic vcan (mtu 16) an FD frame is an error, not a panic.
#[test]
fn fd_frames_cross_an_fd_vcan_both_ways_and_candump_logs_them() {
    if bus().is_none() {
        return;
    }
    let fd_bus = OwnVcan::create("lbfd0", 72);
    let iface = fd_bus.0.clone();
    const LENS: [usize; 16] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
    let mut frames = Vec::new();
    for (k, &len) in LENS.iter().enumerate() {
        let data: Vec<u8> = (0..len).map(|b| (b * 7 + k) as u8).collect();
        let mut f = Frame::new_data(0x100 + k as u32, k % 3 == 0, true, &data).unwrap();
        f.brs = k % 2 == 0;
        frames.push(f);
        if len <= 8 {
            frames.push(Frame::new_data(0x300 + k as u32, k % 2 == 1, false, &data).unwrap());
        }
    }
    let n_each = frames.len();
    rt().block_on(async {
        let log = temp("candump-fd.log");
        let mut child = candump_to(&iface, Some(2 * n_each), &log);
        tokio::time::sleep(Duration::from_millis(500)).await;
        let mut a = SocketCan::open_with(&iface, true).unwrap();
        let mut b = SocketCan::open_with(&iface, true).unwrap();
        let mut classic = SocketCan::open(&iface).unwrap();
        assert!(a.is_fd() && !classic.is_fd());
        let mut seen = Vec::new();
        for f in &frames {
            a.send(f).await.unwrap();
            let got = recv(&mut b).await;
            assert_eq!(got.frame, *f, "a → b");
            seen.push(got);
        }
        for f in &frames {
            b.send(f).await.unwrap();
            let got = recv(&mut a).await;
            assert_eq!(got.frame, *f, "b → a");
            seen.push(got);
        }
        // The classic socket got the classic frames only (twice: from a and from b).
        let mut classic_seen = Vec::new();
        while let Ok(Some(f)) = classic.try_recv() {
            classic_seen.push(f.frame);
        }
        let classic_frames: Vec<Frame> = frames.iter().filter(|f| !f.fd).copied().collect();
        assert_eq!(classic_seen, [classic_frames.clone(), classic_frames].concat());
        let an_fd_frame = *frames.iter().find(|f| f.fd && f.len > 8).unwrap();
        assert!(matches!(
            classic.send(&an_fd_frame).await,
            Err(launchbench::shell::transport::TransportError::FdNotEnabled { .. })
        ));
        assert_eq!(a.stats().missing_timestamps, 0);

        let status = child.wait().unwrap();
        assert!(status.success());
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(text.contains("##"), "candump wrote FD lines: {text}");
        let (theirs, errors) = launchbench::can::candump::read_log(text.as_bytes()).unwrap();
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(theirs.len(), 2 * n_each, "{text}");
        for ((t, _), o) in theirs.iter().zip(&seen) {
            assert_eq!(t.frame, o.frame, "candump's line for {}", o.frame);
            assert_eq!(t.t_ns / 1000, o.t_ns / 1000, "timestamps differ for {}", o.frame);
        }
        let _ = std::fs::remove_file(&log);

        // On a classic vcan an FD socket still carries classic frames; an FD frame is refused
        // by the kernel (EMSGSIZE: longer than the interface takes), an error like any other.
        let classic_bus = OwnVcan::create("lbcl0", 16);
        let mut on_classic = SocketCan::open_with(&classic_bus.0, true).unwrap();
        assert!(on_classic.send(&an_fd_frame).await.is_err());
        on_classic.send(&Frame::data(0x123, &[1]).unwrap()).await.unwrap();
    });
}
