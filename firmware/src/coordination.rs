//! The PeerStatus exchange and the ready barrier.
//!
//! Each drone publishes a PeerStatus several times a second. Receivers keep the newest one per
//! peer by its sequence number, so lost, duplicated and reordered messages do no harm, and a
//! peer that stays silent for the configured time is lost. The barrier is "every peer, fresh,
//! reports this ready flag".

use nalgebra::Vector3;

use crate::config::{CoreConfig, MAX_DRONES, secs_to_us};
use crate::log::Event;
use crate::proto::msg::{FlightPhase, PeerStatus};

/// What happened to one received PeerStatus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Receipt {
    /// Newer than anything before: taken.
    Accepted,
    /// Already seen (same sequence): dropped.
    Duplicate,
    /// Older than the newest seen: dropped.
    Stale,
    /// Our own echo, or a drone outside the formation: dropped.
    NotAPeer,
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Entry {
    status: PeerStatus,
    last_rx_us: u64,
    seen: bool,
    lost: bool,
}

/// What this drone knows of its peers.
#[derive(Debug, Clone, PartialEq)]
pub struct Peers {
    own_id: u8,
    drones: u8,
    timeout_us: u64,
    /// Indexed by drone id - 1; our own slot stays empty.
    entries: [Entry; MAX_DRONES],
    /// A peer went into Hold since the last `take_hold_request` (Hold propagates on the edge,
    /// so a drone that resumes first is not pulled back by a peer still holding).
    hold_request: bool,
}

impl Peers {
    pub fn new(config: &CoreConfig) -> Self {
        Self {
            own_id: config.drone_id,
            drones: config.drones.min(MAX_DRONES as u8),
            timeout_us: secs_to_us(config.coordination.peer_timeout_s),
            entries: [Entry::default(); MAX_DRONES],
            hold_request: false,
        }
    }

    fn index(&self, drone_id: u8) -> Option<usize> {
        (drone_id != self.own_id && drone_id >= 1 && drone_id <= self.drones).then(|| usize::from(drone_id - 1))
    }

    fn peers(&self) -> impl Iterator<Item = &Entry> {
        let own = usize::from(self.own_id.wrapping_sub(1));
        self.entries[..usize::from(self.drones)]
            .iter()
            .enumerate()
            .filter(move |(i, _)| *i != own)
            .map(|(_, e)| e)
    }

    fn fresh(&self, e: &Entry, now_us: u64) -> bool {
        e.seen && now_us.saturating_sub(e.last_rx_us) <= self.timeout_us
    }

    /// Takes one received status; times are our own clock at reception.
    pub fn handle(&mut self, now_us: u64, msg: &PeerStatus) -> Receipt {
        let Some(i) = self.index(msg.drone_id) else {
            return Receipt::NotAPeer;
        };
        let timeout_us = self.timeout_us;
        let e = &mut self.entries[i];
        // After a silence the peer may have restarted its sequence: take whatever comes.
        let silent = !e.seen || now_us.saturating_sub(e.last_rx_us) > timeout_us;
        if !silent {
            let ahead = msg.sequence.wrapping_sub(e.status.sequence) as i32;
            if ahead == 0 {
                return Receipt::Duplicate;
            }
            if ahead < 0 {
                return Receipt::Stale;
            }
        }
        let was_holding = e.seen && e.status.phase == FlightPhase::PHASE_HOLD;
        if msg.phase == FlightPhase::PHASE_HOLD && !was_holding {
            self.hold_request = true;
        }
        e.status = *msg;
        e.last_rx_us = now_us;
        e.seen = true;
        Receipt::Accepted
    }

    /// Notices peers going silent and coming back.
    pub fn poll(&mut self, now_us: u64, mut event: impl FnMut(Event)) {
        let own = usize::from(self.own_id.wrapping_sub(1));
        let timeout_us = self.timeout_us;
        for (i, e) in self.entries[..usize::from(self.drones)].iter_mut().enumerate() {
            if i == own || !e.seen {
                continue;
            }
            let fresh = now_us.saturating_sub(e.last_rx_us) <= timeout_us;
            if e.lost == fresh {
                e.lost = !fresh;
                let drone_id = i as u8 + 1;
                event(if fresh {
                    Event::PeerRestored { drone_id }
                } else {
                    Event::PeerLost { drone_id }
                });
            }
        }
    }

    /// True once after any peer entered Hold.
    pub fn take_hold_request(&mut self) -> bool {
        core::mem::take(&mut self.hold_request)
    }

    /// Every peer has reported and none is silent.
    pub fn all_fresh(&self, now_us: u64) -> bool {
        self.peers().all(|e| self.fresh(e, now_us))
    }

    /// A peer that was heard from has gone silent.
    pub fn any_lost(&self, now_us: u64) -> bool {
        self.peers().any(|e| e.seen && !self.fresh(e, now_us))
    }

    /// The barrier: every peer is fresh and reports `flag` (a `PeerStatus::READY_*` bit).
    pub fn all_ready(&self, now_us: u64, flag: u16) -> bool {
        self.peers()
            .all(|e| self.fresh(e, now_us) && e.status.ready_flags & flag == flag)
    }

    /// Every peer is fresh and in `phase` or reports `flag`.
    pub fn all_in_phase_or_ready(&self, now_us: u64, phase: u8, flag: u16) -> bool {
        self.peers()
            .all(|e| self.fresh(e, now_us) && (e.status.phase == phase || e.status.ready_flags & flag == flag))
    }

    /// Every peer is fresh and its status satisfies `pred`.
    pub fn all(&self, now_us: u64, pred: impl Fn(&PeerStatus) -> bool) -> bool {
        self.peers().all(|e| self.fresh(e, now_us) && pred(&e.status))
    }

    /// Every peer still heard from satisfies `pred` (lost peers are left out).
    pub fn all_fresh_satisfy(&self, now_us: u64, pred: impl Fn(&PeerStatus) -> bool) -> bool {
        self.fresh_statuses(now_us).all(pred)
    }

    /// Some fresh peer is in `phase` (a `FlightPhase::PHASE_*` code).
    pub fn any_in_phase(&self, now_us: u64, phase: u8) -> bool {
        self.peers().any(|e| self.fresh(e, now_us) && e.status.phase == phase)
    }

    /// The newest status of every fresh peer.
    pub fn fresh_statuses(&self, now_us: u64) -> impl Iterator<Item = &PeerStatus> {
        self.peers().filter(move |e| self.fresh(e, now_us)).map(|e| &e.status)
    }

    /// Fresh peers' positions in the world frame, with their ids.
    pub fn positions(&self, now_us: u64) -> impl Iterator<Item = (u8, Vector3<f32>)> + '_ {
        self.fresh_statuses(now_us)
            .map(|s| (s.drone_id, Vector3::from(s.position)))
    }

    /// The newest status of `drone_id`, fresh or not.
    pub fn status(&self, drone_id: u8) -> Option<&PeerStatus> {
        self.index(drone_id)
            .map(|i| &self.entries[i])
            .filter(|e| e.seen)
            .map(|e| &e.status)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::msg::PeerStatus as P;

    fn peers() -> Peers {
        Peers::new(&CoreConfig::default())
    }

    fn status(drone_id: u8, sequence: u32, ready_flags: u16) -> PeerStatus {
        PeerStatus {
            drone_id,
            sequence,
            ready_flags,
            ..PeerStatus::default()
        }
    }

    #[test]
    fn duplicates_and_reordered_messages_are_dropped() {
        let mut p = peers();
        assert_eq!(p.handle(0, &status(2, 5, P::READY_SETUP)), Receipt::Accepted);
        assert_eq!(p.handle(10, &status(2, 5, 0)), Receipt::Duplicate);
        assert_eq!(p.handle(20, &status(2, 4, 0)), Receipt::Stale);
        assert_eq!(p.status(2).map(|s| s.ready_flags), Some(P::READY_SETUP));
        // A lost message (sequence 6) in between is no problem.
        assert_eq!(p.handle(30, &status(2, 7, 0)), Receipt::Accepted);
        assert_eq!(p.handle(40, &status(2, 6, P::READY_SETUP)), Receipt::Stale);
        assert_eq!(p.status(2).map(|s| s.ready_flags), Some(0));
    }

    #[test]
    fn sequence_wraps_around() {
        let mut p = peers();
        p.handle(0, &status(2, u32::MAX, 0));
        assert_eq!(p.handle(1, &status(2, 0, 0)), Receipt::Accepted);
        assert_eq!(p.handle(2, &status(2, u32::MAX, 0)), Receipt::Stale);
    }

    #[test]
    fn own_echo_and_strangers_are_not_peers() {
        let mut p = peers();
        assert_eq!(p.handle(0, &status(1, 1, 0)), Receipt::NotAPeer);
        assert_eq!(p.handle(0, &status(4, 1, 0)), Receipt::NotAPeer);
        assert_eq!(p.handle(0, &status(0, 1, 0)), Receipt::NotAPeer);
    }

    #[test]
    fn barrier_needs_every_peer_fresh_and_ready() {
        let mut p = peers();
        assert!(!p.all_ready(0, P::READY_SETUP));
        p.handle(0, &status(2, 1, P::READY_SETUP));
        assert!(!p.all_ready(0, P::READY_SETUP), "peer 3 not heard yet");
        p.handle(0, &status(3, 1, P::READY_SETUP | P::READY_AT_HEIGHT));
        assert!(p.all_ready(100_000, P::READY_SETUP));
        assert!(!p.all_ready(100_000, P::READY_AT_HEIGHT));
        // Silent past the 0.5 s timeout: no longer counts.
        assert!(!p.all_ready(600_000, P::READY_SETUP));
    }

    #[test]
    fn silent_peer_is_lost_then_restored_even_with_a_restarted_sequence() {
        let mut p = peers();
        p.handle(0, &status(2, 100, 0));
        p.handle(0, &status(3, 100, 0));
        let mut events = heapless::Vec::<Event, 4>::new();
        p.poll(400_000, |e| events.push(e).unwrap());
        assert!(events.is_empty() && !p.any_lost(400_000));
        p.handle(450_000, &status(3, 101, 0));
        p.poll(600_000, |e| events.push(e).unwrap());
        assert_eq!(events.as_slice(), &[Event::PeerLost { drone_id: 2 }]);
        assert!(p.any_lost(600_000));
        // Peer 2 rebooted: its sequence starts again at 1.
        assert_eq!(p.handle(700_000, &status(2, 1, 0)), Receipt::Accepted);
        p.poll(700_000, |e| events.push(e).unwrap());
        assert_eq!(events[1], Event::PeerRestored { drone_id: 2 });
    }

    #[test]
    fn hold_propagates_on_the_edge_only() {
        let mut p = peers();
        let hold = PeerStatus {
            phase: FlightPhase::PHASE_HOLD,
            ..status(2, 1, 0)
        };
        p.handle(0, &hold);
        assert!(p.take_hold_request());
        assert!(!p.take_hold_request());
        p.handle(1, &PeerStatus { sequence: 2, ..hold });
        assert!(!p.take_hold_request(), "still holding is not a new request");
        p.handle(
            2,
            &PeerStatus {
                sequence: 3,
                phase: FlightPhase::PHASE_HOVER,
                ..hold
            },
        );
        p.handle(3, &PeerStatus { sequence: 4, ..hold });
        assert!(p.take_hold_request());
    }

    #[test]
    fn phase_queries_see_fresh_peers_only() {
        let mut p = peers();
        p.handle(
            0,
            &PeerStatus {
                phase: FlightPhase::PHASE_MISSION,
                ..status(2, 1, 0)
            },
        );
        p.handle(
            0,
            &PeerStatus {
                phase: FlightPhase::PHASE_HOVER,
                ..status(3, 1, P::READY_TENSIONED)
            },
        );
        assert!(p.any_in_phase(0, FlightPhase::PHASE_MISSION));
        assert!(!p.all_ready(0, P::READY_TENSIONED));
        assert!(p.all_in_phase_or_ready(0, FlightPhase::PHASE_MISSION, P::READY_TENSIONED));
        assert!(!p.any_in_phase(10_000_000, FlightPhase::PHASE_MISSION));
        assert_eq!(p.positions(0).count(), 2);
    }
}
