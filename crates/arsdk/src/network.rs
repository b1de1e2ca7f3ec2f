//! The ARNetwork layer over ARNetworkAL frames, sans-IO: the caller passes the time in
//! (seconds, monotonic), hands over every datagram received and sends what
//! [`Network::poll_transmit`] gives.
//!
//! - Each buffer numbers its frames (u8, wrapping).
//! - Our acknowledged buffer (11) has one frame in flight: it is sent again every
//!   `retry_interval` until the drone's ACK (buffer 128 + 11, payload the sequence
//!   number) arrives, at most `max_retries` times; then it is given up and counted.
//!   The others wait in a bounded queue (a landing may go to its front).
//! - The drone's acknowledged frames are acknowledged on buffer 128 + id; one received
//!   twice (our ACK was lost) is acknowledged again but delivered once.
//! - The drone's pings (buffer 0) are answered by a pong (buffer 1) with the same payload.

use std::collections::VecDeque;

use crate::command::Command;
use crate::frame::{DataType, Frame, FrameError, Frames};

pub const PING: u8 = 0;
pub const PONG: u8 = 1;
/// The drone's acknowledged data (settings, flying state).
pub const D2C_ACK: u8 = 127;
/// The drone's unacknowledged data (position, speed, attitude, battery).
pub const D2C_NON_ACK: u8 = 126;
/// ACKs for buffer `id` travel on buffer `ACK_OFFSET + id`.
pub const ACK_OFFSET: u8 = 128;

/// Our buffers to the drone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutBuffer {
    /// 10: unacknowledged (PCMD, repeated at its rate anyway).
    NonAck,
    /// 11: acknowledged and retransmitted (take-off, landing, settings).
    Ack,
    /// 12: high priority, low-latency data (emergency).
    Emergency,
}

impl OutBuffer {
    pub fn id(self) -> u8 {
        match self {
            Self::NonAck => 10,
            Self::Ack => 11,
            Self::Emergency => 12,
        }
    }

    pub fn data_type(self) -> DataType {
        match self {
            Self::NonAck => DataType::Data,
            Self::Ack => DataType::DataWithAck,
            Self::Emergency => DataType::LowLatency,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkConfig {
    /// Seconds between two sends of an unacknowledged frame.
    pub retry_interval: f64,
    /// Sends after the first before the frame is given up.
    pub max_retries: u32,
    /// Acknowledged frames waiting behind the one in flight; more are refused.
    pub max_queue: usize,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            retry_interval: 0.15,
            max_retries: 10,
            max_queue: 32,
        }
    }
}

/// The data of a frame for the layer above (commands on buffers 126 and 127).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Received {
    pub buffer: u8,
    pub payload: Vec<u8>,
}

/// What came in and what happened to it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NetworkCounters {
    pub datagrams_in: u64,
    pub frames_in: u64,
    pub frames_out: u64,
    /// Frames that did not decode (each ends its datagram).
    pub bad_frames: u64,
    /// Bytes given up after a bad frame.
    pub garbage_bytes: u64,
    pub pings: u64,
    pub acks_in: u64,
    /// ACKs for nothing in flight.
    pub stray_acks: u64,
    /// The drone's acknowledged frames received again.
    pub duplicates: u64,
    pub retransmissions: u64,
    /// Our frames given up after `max_retries`.
    pub ack_timeouts: u64,
    /// Acknowledged frames refused because the queue was full.
    pub queue_overflows: u64,
}

#[derive(Debug, Clone)]
struct Pending {
    sequence: u8,
    bytes: Vec<u8>,
    sent_at: f64,
    sends: u32,
}

#[derive(Debug)]
pub struct Network {
    config: NetworkConfig,
    next_sequence: [u8; 256],
    last_acked_in: [Option<u8>; 256],
    in_flight: Option<Pending>,
    /// Payloads for buffer 11 waiting for the one in flight.
    waiting: VecDeque<Vec<u8>>,
    transmit: VecDeque<Vec<u8>>,
    received: VecDeque<Received>,
    last_frame_at: Option<f64>,
    pub counters: NetworkCounters,
}

/// Bound on queued outgoing datagrams and received payloads between two polls.
const MAX_PENDING_IO: usize = 1024;

impl Network {
    pub fn new(config: NetworkConfig) -> Self {
        Self {
            config,
            next_sequence: [0; 256],
            last_acked_in: [None; 256],
            in_flight: None,
            waiting: VecDeque::new(),
            transmit: VecDeque::new(),
            received: VecDeque::new(),
            last_frame_at: None,
            counters: NetworkCounters::default(),
        }
    }

    /// Forgets the connection (sequence numbers, frames in flight): for a new handshake.
    /// The counters stay.
    pub fn reset(&mut self) {
        let counters = std::mem::take(&mut self.counters);
        *self = Self::new(self.config);
        self.counters = counters;
    }

    /// When the last well-formed frame arrived.
    pub fn last_frame_at(&self) -> Option<f64> {
        self.last_frame_at
    }

    /// Acknowledged frames not acknowledged yet (in flight and waiting).
    pub fn unacknowledged(&self) -> usize {
        usize::from(self.in_flight.is_some()) + self.waiting.len()
    }

    /// Queues `command` on its buffer.
    pub fn send(&mut self, now: f64, command: &Command) {
        self.send_payload(now, command.buffer(), command.encode());
    }

    /// Queues `command` ahead of the acknowledged frames waiting (not of the one in
    /// flight): for a landing that must not wait behind settings.
    pub fn send_first(&mut self, now: f64, command: &Command) {
        self.send_payload_at(now, command.buffer(), command.encode(), true);
    }

    pub fn send_payload(&mut self, now: f64, buffer: OutBuffer, payload: Vec<u8>) {
        self.send_payload_at(now, buffer, payload, false);
    }

    fn send_payload_at(&mut self, now: f64, buffer: OutBuffer, payload: Vec<u8>, first: bool) {
        match buffer {
            OutBuffer::Ack => {
                // A command repeated while its copy still waits would only lengthen the
                // queue.
                if self.waiting.contains(&payload) {
                    return;
                }
                if self.waiting.len() >= self.config.max_queue {
                    self.counters.queue_overflows += 1;
                    return;
                }
                if first {
                    self.waiting.push_front(payload);
                } else {
                    self.waiting.push_back(payload);
                }
                self.start_next(now);
            }
            _ => {
                let sequence = self.sequence(buffer.id());
                self.push_frame(buffer.data_type(), buffer.id(), sequence, &payload);
            }
        }
    }

    fn sequence(&mut self, buffer: u8) -> u8 {
        let s = &mut self.next_sequence[buffer as usize];
        *s = s.wrapping_add(1);
        *s
    }

    fn push_frame(&mut self, data_type: DataType, buffer: u8, sequence: u8, payload: &[u8]) {
        let bytes = Frame {
            data_type,
            buffer,
            sequence,
            payload,
        }
        .to_bytes();
        self.push_bytes(bytes);
    }

    fn push_bytes(&mut self, bytes: Vec<u8>) {
        if self.transmit.len() < MAX_PENDING_IO {
            self.counters.frames_out += 1;
            self.transmit.push_back(bytes);
        }
    }

    fn start_next(&mut self, now: f64) {
        if self.in_flight.is_some() {
            return;
        }
        let Some(payload) = self.waiting.pop_front() else {
            return;
        };
        let id = OutBuffer::Ack.id();
        let sequence = self.sequence(id);
        let bytes = Frame {
            data_type: DataType::DataWithAck,
            buffer: id,
            sequence,
            payload: &payload,
        }
        .to_bytes();
        self.push_bytes(bytes.clone());
        self.in_flight = Some(Pending {
            sequence,
            bytes,
            sent_at: now,
            sends: 1,
        });
    }

    /// Retransmits the frame in flight when its ACK is late; gives it up after
    /// `max_retries`.
    pub fn tick(&mut self, now: f64) {
        let Some(p) = &mut self.in_flight else {
            return;
        };
        if now - p.sent_at < self.config.retry_interval {
            return;
        }
        if p.sends > self.config.max_retries {
            self.counters.ack_timeouts += 1;
            self.in_flight = None;
            self.start_next(now);
            return;
        }
        p.sends += 1;
        p.sent_at = now;
        let bytes = p.bytes.clone();
        self.counters.retransmissions += 1;
        self.push_bytes(bytes);
    }

    /// Takes in one datagram from the drone. Returns the frame error that ended it early,
    /// if any (already counted); the frames before it are handled.
    pub fn handle_datagram(&mut self, now: f64, datagram: &[u8]) -> Result<(), FrameError> {
        self.counters.datagrams_in += 1;
        let mut frames = Frames::new(datagram);
        while let Some(frame) = frames.next() {
            match frame {
                Ok(frame) => self.handle_frame(now, frame),
                Err(e) => {
                    self.counters.bad_frames += 1;
                    self.counters.garbage_bytes += frames.remaining() as u64;
                    return Err(e);
                }
            }
        }
        Ok(())
    }

    fn handle_frame(&mut self, now: f64, frame: Frame<'_>) {
        self.counters.frames_in += 1;
        self.last_frame_at = Some(now);
        match frame.data_type {
            DataType::Ack => {
                self.counters.acks_in += 1;
                let acked = frame.buffer.wrapping_sub(ACK_OFFSET);
                let matches = self.in_flight.as_ref().is_some_and(|p| {
                    acked == OutBuffer::Ack.id() && frame.payload.first() == Some(&p.sequence)
                });
                if matches {
                    self.in_flight = None;
                    self.start_next(now);
                } else {
                    self.counters.stray_acks += 1;
                }
            }
            DataType::DataWithAck => {
                let ack_buffer = frame.buffer.wrapping_add(ACK_OFFSET);
                let sequence = self.sequence(ack_buffer);
                self.push_frame(DataType::Ack, ack_buffer, sequence, &[frame.sequence]);
                let last = &mut self.last_acked_in[frame.buffer as usize];
                if *last == Some(frame.sequence) {
                    self.counters.duplicates += 1;
                    return;
                }
                *last = Some(frame.sequence);
                self.deliver(frame);
            }
            DataType::Data | DataType::LowLatency => {
                if frame.buffer == PING {
                    self.counters.pings += 1;
                    let sequence = self.sequence(PONG);
                    self.push_frame(DataType::Data, PONG, sequence, frame.payload);
                } else if frame.buffer != PONG {
                    self.deliver(frame);
                }
            }
        }
    }

    fn deliver(&mut self, frame: Frame<'_>) {
        if self.received.len() < MAX_PENDING_IO {
            self.received.push_back(Received {
                buffer: frame.buffer,
                payload: frame.payload.to_vec(),
            });
        }
    }

    /// The next datagram to send to the drone's c2d port.
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.transmit.pop_front()
    }

    /// The next payload received on a data buffer.
    pub fn poll_received(&mut self) -> Option<Received> {
        self.received.pop_front()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::decode_one;

    fn frames_out(n: &mut Network) -> Vec<Vec<u8>> {
        std::iter::from_fn(|| n.poll_transmit()).collect()
    }

    #[test]
    fn pings_are_answered_by_pongs_with_the_same_payload() {
        let mut n = Network::new(NetworkConfig::default());
        let ping = [2u8, 0, 77, 15, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8];
        n.handle_datagram(0.0, &ping).unwrap();
        let out = frames_out(&mut n);
        assert_eq!(out.len(), 1);
        let (pong, _) = decode_one(&out[0]).unwrap();
        assert_eq!((pong.data_type, pong.buffer), (DataType::Data, PONG));
        assert_eq!(pong.payload, &ping[7..]);
        assert!(n.poll_received().is_none());
    }

    #[test]
    fn acknowledged_frames_are_retransmitted_until_acked_then_the_next_goes() {
        let config = NetworkConfig {
            retry_interval: 0.1,
            max_retries: 3,
            max_queue: 4,
        };
        let mut n = Network::new(config);
        n.send(0.0, &Command::TakeOff);
        n.send(0.0, &Command::Landing);
        let first = frames_out(&mut n);
        assert_eq!(first.len(), 1, "one frame in flight");
        let (f, _) = decode_one(&first[0]).unwrap();
        assert_eq!((f.data_type, f.buffer), (DataType::DataWithAck, 11));
        let seq = f.sequence;
        n.tick(0.05);
        assert!(frames_out(&mut n).is_empty());
        n.tick(0.1);
        let again = frames_out(&mut n);
        assert_eq!(again, first, "the same bytes, the same sequence number");
        // A wrong ACK changes nothing; the right one releases the landing.
        n.handle_datagram(0.12, &[1, 139, 0, 8, 0, 0, 0, seq.wrapping_add(5)])
            .unwrap();
        assert!(frames_out(&mut n).is_empty());
        assert_eq!(n.counters.stray_acks, 1);
        n.handle_datagram(0.13, &[1, 139, 0, 8, 0, 0, 0, seq])
            .unwrap();
        let next = frames_out(&mut n);
        let (landing, _) = decode_one(&next[0]).unwrap();
        assert_eq!(landing.payload, Command::Landing.encode());
        assert_eq!(landing.sequence, seq.wrapping_add(1));
        // Never acked: given up after three retries.
        for k in 1..=5 {
            n.tick(0.13 + 0.1 * k as f64);
        }
        assert_eq!(frames_out(&mut n).len(), 3);
        assert_eq!(n.counters.ack_timeouts, 1);
        assert_eq!(n.unacknowledged(), 0);
    }

    #[test]
    fn urgent_frames_go_first_and_repeats_do_not_pile_up() {
        let mut n = Network::new(NetworkConfig::default());
        n.send(0.0, &Command::AllSettings);
        n.send(0.0, &Command::AllStates);
        n.send(0.0, &Command::AllStates);
        n.send_first(0.0, &Command::Landing);
        assert_eq!(n.unacknowledged(), 3);
        let first = frames_out(&mut n);
        let (f, _) = decode_one(&first[0]).unwrap();
        assert_eq!(f.payload, Command::AllSettings.encode());
        n.handle_datagram(0.1, &[1, 139, 0, 8, 0, 0, 0, f.sequence])
            .unwrap();
        let second = frames_out(&mut n);
        let (next, _) = decode_one(&second[0]).unwrap();
        assert_eq!(next.payload, Command::Landing.encode());
    }

    #[test]
    fn the_drones_acked_frames_are_acked_and_delivered_once() {
        let mut n = Network::new(NetworkConfig::default());
        let flying = [4u8, 127, 9, 15, 0, 0, 0, 1, 4, 1, 0, 3, 0, 0, 0];
        n.handle_datagram(0.0, &flying).unwrap();
        n.handle_datagram(0.1, &flying).unwrap();
        let acks = frames_out(&mut n);
        assert_eq!(acks.len(), 2);
        for a in &acks {
            let (ack, _) = decode_one(a).unwrap();
            assert_eq!(
                (ack.data_type, ack.buffer, ack.payload),
                (DataType::Ack, 255, &[9u8][..])
            );
        }
        assert_eq!(n.poll_received().map(|r| r.buffer), Some(127));
        assert!(n.poll_received().is_none());
        assert_eq!(n.counters.duplicates, 1);
    }

    #[test]
    fn garbage_is_counted_and_the_good_frames_before_it_are_kept() {
        let mut n = Network::new(NetworkConfig::default());
        let mut datagram = vec![2u8, 126, 1, 9, 0, 0, 0, 0, 5];
        datagram.extend_from_slice(b"garbage!");
        assert!(n.handle_datagram(1.0, &datagram).is_err());
        assert_eq!(n.counters.bad_frames, 1);
        assert_eq!(n.counters.garbage_bytes, 8);
        assert_eq!(n.poll_received().map(|r| r.payload), Some(vec![0, 5]));
        assert_eq!(n.last_frame_at(), Some(1.0));
    }
}
