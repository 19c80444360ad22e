//! Recordings and CAN logs read into sessions for [`crate::replay`]: an MCAP recording's
//! core inputs (`/can/raw`, `/bench/clock`, `/bench/uav_mass`), its attachments and recorded
//! channels; a candump, Vector ASC or BLF log's frames (read by [`super::logs`]), with a
//! synthesised clock.

use crate::can::frame::{is_fd_len, CLASSIC_MAX_DATA, MAX_DATA};
use crate::can::log::{Log, LogKind};
use crate::can::{asc, blf, candump, Frame, FrameKind, TimedFrame};
use crate::replay::{with_synthetic_clock, Input, ReplayError, Session, COMPARED_TOPICS};
use crate::shell::{input, recorder};
use std::path::Path;

fn read_err(path: &Path, message: impl Into<String>) -> ReplayError {
    ReplayError::Read {
        path: path.display().to_string(),
        message: message.into(),
    }
}

fn frame_from_json(v: &serde_json::Value) -> Option<TimedFrame> {
    let t_ns = v["t_ns"].as_u64()?;
    let id = u32::try_from(v["id"].as_u64()?).ok()?;
    let kind = match v["kind"].as_str()? {
        "data" => FrameKind::Data,
        "remote" => FrameKind::Remote,
        "error" => FrameKind::Error,
        _ => return None,
    };
    // Recordings from before CAN FD have no `fd` (nor `brs`, `esi`): classic frames.
    let fd = v.get("fd").map_or(Some(false), serde_json::Value::as_bool)?;
    let flag = |name: &str| v.get(name).map_or(Some(false), serde_json::Value::as_bool);
    let (brs, esi) = (flag("brs")?, flag("esi")?);
    let max = if fd { MAX_DATA } else { CLASSIC_MAX_DATA };
    let len = u8::try_from(v["len"].as_u64()?)
        .ok()
        .filter(|&l| l as usize <= max && (!fd || is_fd_len(l as usize)))?;
    let hex = v["data"].as_str()?;
    let mut data = [0u8; MAX_DATA];
    if hex.len() % 2 != 0 || hex.len() / 2 > len as usize {
        return None;
    }
    for (i, b) in data.iter_mut().enumerate().take(hex.len() / 2) {
        *b = u8::from_str_radix(hex.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(TimedFrame {
        t_ns,
        frame: Frame {
            id,
            extended: v["extended"].as_bool()?,
            kind,
            len,
            fd,
            brs,
            esi,
            data,
        },
    })
}

/// Reads a recording (MCAP) or a CAN log (candump, Vector ASC or BLF), told by its content:
/// an MCAP recording whole (memory its size, within [`input::RECORDING`]'s bound), a log
/// through [`super::logs`]. All of a log's channels.
pub fn read(path: &Path) -> Result<Session, ReplayError> {
    read_channel(path, None)
}

/// [`read`], of a log only the frames of `channel` (an MCAP recording has one bus: refused).
pub fn read_channel(path: &Path, channel: Option<&str>) -> Result<Session, ReplayError> {
    let io_err = |e: std::io::Error| read_err(path, format!("cannot read it: {e}"));
    let kind = super::logs::kind_of(path).map_err(io_err)?;
    match kind {
        Some(LogKind::Mcap) => {
            if channel.is_some() {
                return Err(read_err(
                    path,
                    "--channel picks a bus of a CAN log; an MCAP recording has one",
                ));
            }
            let buf = input::read_bytes(path, &input::RECORDING).map_err(io_err)?;
            read_mcap(path, &buf)
        }
        Some(LogKind::Candump) if channel.is_none() => {
            read_candump(path, input::reader(Some(path), &input::CANDUMP).map_err(io_err)?)
        }
        Some(_) => {
            let log = super::logs::read(path, channel).map_err(|e| read_err(path, e.message))?;
            from_log(path, log, channel)
        }
        None => Err(read_err(path, super::logs::NOT_A_LOG)),
    }
}

/// A log's frames as a session, its clock synthesised.
fn from_log(path: &Path, log: Log, channel: Option<&str>) -> Result<Session, ReplayError> {
    if log.frames.is_empty() {
        let why = log
            .bad
            .first
            .as_ref()
            .map_or("no frames".to_string(), |e| e.to_string());
        return Err(read_err(
            path,
            format!("a {} log without frames ({why})", log.kind.name()),
        ));
    }
    let notes = super::logs::notes(&log, channel);
    let (inputs, clock) = with_synthetic_clock(log.frames.into_iter().map(|f| Input::Frame(f.tf)).collect());
    Ok(Session {
        source: path.display().to_string(),
        format: log.kind.name(),
        inputs,
        clock,
        unreadable_lines: log.bad.count,
        synthetic_clock: true,
        notes,
        ..Default::default()
    })
}

/// A recording (MCAP) or candump log from its bytes, as [`read`] reads a file; `path` names it.
pub fn read_bytes(path: &Path, buf: &[u8]) -> Result<Session, ReplayError> {
    match crate::can::log::sniff(buf) {
        Some(LogKind::Mcap) => read_mcap(path, buf),
        Some(LogKind::Blf) => from_log(
            path,
            blf::read(buf).ok_or_else(|| read_err(path, super::logs::NOT_A_LOG))?,
            None,
        ),
        Some(LogKind::Asc) => from_log(path, asc::read(buf).map_err(|e| read_err(path, e.to_string()))?, None),
        Some(LogKind::Mf4) => from_log(
            path,
            crate::can::mdf4::read(buf).ok_or_else(|| read_err(path, super::logs::NOT_A_LOG))?,
            None,
        ),
        _ => read_candump(path, buf),
    }
}

fn read_mcap(path: &Path, buf: &[u8]) -> Result<Session, ReplayError> {
    let mut s = Session {
        source: path.display().to_string(),
        format: "mcap",
        ..Default::default()
    };
    let mut has_clock = false;
    // Every channel seen, in order: a whole file without launchbench's is not one of its recordings.
    let mut channels: Vec<String> = Vec::new();
    let mut failed: Option<ReplayError> = None;
    let mut one = |m: super::mcap_in::Message<'_>| -> Result<(), ReplayError> {
        let topic = m.topic;
        if !channels.iter().any(|c| c == topic) {
            channels.push(topic.to_string());
        }
        match topic {
            "/can/raw" | "/bench/clock" | "/bench/uav_mass" | "/bench/bus" => {
                let v: serde_json::Value = serde_json::from_slice(m.data).map_err(|e| {
                    read_err(
                        path,
                        format!("{} message {}: {e}", crate::excerpt::excerpt(topic), m.sequence),
                    )
                })?;
                let bad = || {
                    read_err(
                        path,
                        format!(
                            "{} message {} is not a launchbench record",
                            crate::excerpt::excerpt(topic),
                            m.sequence
                        ),
                    )
                };
                s.inputs.push(match topic {
                    "/can/raw" => Input::Frame(frame_from_json(&v).ok_or_else(bad)?),
                    "/bench/clock" => {
                        has_clock = true;
                        Input::Tick(v["t_ns"].as_u64().ok_or_else(bad)?)
                    }
                    "/bench/bus" => Input::Bus {
                        t_ns: v["t_ns"].as_u64().ok_or_else(bad)?,
                        up: v["up"].as_bool().ok_or_else(bad)?,
                        detail: v["detail"].as_str().unwrap_or_default().to_string(),
                    },
                    _ => Input::UavMass {
                        t_ns: m.log_time,
                        kg: v["uav_mass_kg"].as_f64().ok_or_else(bad)?,
                    },
                });
            }
            "/launcher/stall" => {
                let v: serde_json::Value = serde_json::from_slice(m.data).unwrap_or_default();
                if let (Some(from), Some(d)) = (v["start_ns"].as_u64(), v["duration_ns"].as_u64()) {
                    s.launcher_stalls.push(crate::bench::record::LauncherStall {
                        from_ns: from,
                        to_ns: from.saturating_add(d),
                    });
                }
            }
            "/session" => {
                if let Ok(st) = serde_json::from_slice::<recorder::SessionStats>(m.data) {
                    s.recorder_dropped = s.recorder_dropped.max(st.recorder_dropped);
                }
            }
            t if COMPARED_TOPICS.contains(&t) => {
                s.recorded.entry(t.to_string()).or_default().push(m.data.to_vec());
            }
            _ => {}
        }
        Ok(())
    };
    let walked = super::mcap_in::messages(buf, |m| {
        if failed.is_none() {
            failed = one(m).err();
        }
    });
    if let Some(e) = failed {
        return Err(e);
    }
    if let Err(e) = walked {
        s.truncated = Some(format!("reading stopped: {e}"));
    }
    let mut library = String::new();
    {
        for rec in super::mcap_in::Records::new(buf, true).map_while(Result::ok) {
            match rec {
                mcap::records::Record::Header(h) => library = h.library,
                mcap::records::Record::Metadata(md) => s.metadata.extend(md.metadata),
                mcap::records::Record::Attachment { header, data, .. } => {
                    let text = String::from_utf8_lossy(&data).into_owned();
                    match header.name.as_str() {
                        "bench-config.toml" => s.config_text = Some(text),
                        "launcher.dbc" => s.dbc_text = Some(text),
                        "plan.toml" => s.plan_text = Some(text),
                        _ => {}
                    }
                }
                _ => {}
            }
        }
    }
    if s.truncated.is_none() && buf.ends_with(mcap::MAGIC) {
        if let Some(why) = crate::shell::inspect::not_launchbench(channels.iter().map(String::as_str), &library) {
            // Replaying it would compare nothing and call that identical.
            return Err(read_err(path, why));
        }
    }
    if !has_clock {
        s.synthetic_clock = true;
        (s.inputs, s.clock) = with_synthetic_clock(std::mem::take(&mut s.inputs));
    }
    Ok(s)
}

fn read_candump(path: &Path, log: impl std::io::BufRead) -> Result<Session, ReplayError> {
    let not_a_log = || read_err(path, super::logs::NOT_A_LOG);
    let (frames, errors) = candump::read_log_checked(log)
        .map_err(|e| read_err(path, e.to_string()))?
        .ok_or_else(not_a_log)?;
    if frames.is_empty() {
        let why = errors.first().map_or("no frames".to_string(), |e| e.to_string());
        return Err(read_err(
            path,
            format!("neither an MCAP recording nor a candump log with frames ({why})"),
        ));
    }
    let (inputs, clock) = with_synthetic_clock(frames.into_iter().map(|(f, _)| Input::Frame(f)).collect());
    Ok(Session {
        source: path.display().to_string(),
        format: "candump",
        inputs,
        clock,
        unreadable_lines: errors.len(),
        synthetic_clock: true,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::Record;

    #[test]
    fn raw_frames_read_back_from_their_messages_fd_and_classic() {
        let mut fd = Frame::new_data(0x18DA_F110, true, true, &[0xC3; 48]).unwrap();
        fd.brs = true;
        let mut remote = Frame::data(0x123, &[]).unwrap();
        remote.kind = FrameKind::Remote;
        remote.len = 4;
        for frame in [
            fd,
            Frame::new_data(0x7FF, false, true, &[]).unwrap(),
            Frame::data(0x101, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            Frame::error(0x40, [0, 0, 0, 0, 0, 0, 9, 9]),
            remote,
        ] {
            let tf = TimedFrame { t_ns: 42, frame };
            let (_, _, v) = crate::topics::message(&Record::Raw(tf));
            assert_eq!(frame_from_json(&v), Some(tf), "{v}");
        }
    }

    #[test]
    fn a_recording_from_before_fd_reads_as_classic_and_bad_fd_messages_do_not() {
        let old =
            serde_json::json!({"t_ns": 5, "id": 0x110, "kind": "data", "len": 2, "data": "0A0B", "extended": false});
        let f = frame_from_json(&old).unwrap().frame;
        assert_eq!(f, Frame::data(0x110, &[10, 11]).unwrap());
        for bad in [
            serde_json::json!({"t_ns": 5, "id": 1, "kind": "data", "len": 12, "data": "", "extended": false}),
            serde_json::json!({"t_ns": 5, "id": 1, "kind": "data", "len": 10, "data": "", "extended": false, "fd": true}),
            serde_json::json!({"t_ns": 5, "id": 1, "kind": "data", "len": 65, "data": "", "extended": false, "fd": true}),
            serde_json::json!({"t_ns": 5, "id": 1, "kind": "data", "len": 1, "data": "0A0B", "extended": false, "fd": true}),
            serde_json::json!({"t_ns": 5, "id": 1, "kind": "data", "len": 1, "data": "0A", "extended": false, "fd": "yes"}),
        ] {
            assert_eq!(frame_from_json(&bad), None, "{bad}");
        }
    }
}
