//! Message helpers shared by the host backend and the emulator.

use super::pb;
use crate::actions::{Action, Actuation};

pub fn hello(protocol_version: u32) -> pb::HostFrame {
    pb::HostFrame {
        body: Some(pb::host_frame::Body::Hello(pb::Hello { protocol_version })),
    }
}

/// A command for one channel's actuation: the action index when it is one of
/// the 12, else duty + fan. Channel 0's is byte-for-byte a v1 command.
pub fn command(seq: u32, channel: u32, actuation: Actuation, deadman_ms: u32) -> pb::HostFrame {
    let act = match Action::from_actuation(actuation) {
        Some(a) => pb::command::Actuation::Action(a.index() as u32),
        None => pb::command::Actuation::DutyFan(pb::DutyFan {
            duty_permille: (actuation.duty_pct * 10.0).round().clamp(0.0, 1000.0) as u32,
            fan: actuation.fan,
        }),
    };
    pb::HostFrame {
        body: Some(pb::host_frame::Body::Command(pb::Command {
            seq,
            actuation: Some(act),
            deadman_ms,
            channel,
        })),
    }
}

/// The actuation a command asks for, or `None` when it is invalid.
pub fn command_actuation(cmd: &pb::Command) -> Option<Actuation> {
    match cmd.actuation.as_ref()? {
        pb::command::Actuation::Action(i) => {
            Action::from_index(*i as usize).ok().map(Action::actuation)
        }
        pb::command::Actuation::DutyFan(d) if d.duty_permille <= 1000 => Some(Actuation {
            duty_pct: f64::from(d.duty_permille) / 10.0,
            fan: d.fan,
        }),
        pb::command::Actuation::DutyFan(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_travel_as_indices_other_actuations_as_duty() {
        let c = command(1, 0, Action::heat_level(3).actuation(), 1000);
        let Some(pb::host_frame::Body::Command(cmd)) = c.body else {
            panic!()
        };
        assert_eq!(cmd.actuation, Some(pb::command::Actuation::Action(3)));
        assert_eq!(
            command_actuation(&cmd),
            Some(Action::heat_level(3).actuation())
        );
        let calib = Actuation {
            duty_pct: 55.5,
            fan: true,
        };
        let Some(pb::host_frame::Body::Command(cmd)) = command(2, 0, calib, 0).body else {
            panic!()
        };
        assert_eq!(command_actuation(&cmd), Some(calib));
        let bad = pb::Command {
            seq: 3,
            actuation: Some(pb::command::Actuation::Action(12)),
            deadman_ms: 0,
            channel: 0,
        };
        assert_eq!(command_actuation(&bad), None);
    }
}
