//! LAUNCHER_STATE.State: the launcher's state machine as the bench sees it.

/// LAUNCHER_STATE.State values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LauncherState {
    Idle = 0,
    Charging = 1,
    Armed = 2,
    Firing = 3,
    Stopped = 4,
    Fault = 5,
}

impl LauncherState {
    pub fn from_raw(v: i64) -> Option<Self> {
        Some(match v {
            0 => Self::Idle,
            1 => Self::Charging,
            2 => Self::Armed,
            3 => Self::Firing,
            4 => Self::Stopped,
            5 => Self::Fault,
            _ => return None,
        })
    }
}

impl LauncherState {
    /// The state a LAUNCHER_STATE frame reports; None for another frame or an unknown value.
    pub fn from_frame(f: &crate::can::Frame) -> Option<Self> {
        if f.kind != crate::can::FrameKind::Data || f.id != super::ids::LAUNCHER_STATE {
            return None;
        }
        let m = super::codec().message_of(f.id, f.extended)?;
        let (_, state) = m.signal("State")?;
        Self::from_raw(state.decode_raw(f.payload()))
    }
}
