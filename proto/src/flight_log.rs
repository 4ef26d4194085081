//! slung's flight log: proto messages written as ULog, the way PX4's logger writes uORB topics,
//! so pyulog, PlotJuggler and Flight Review read it.
//!
//! Every topic's format is written up front (the format's definitions section); a topic instance
//! is subscribed the first time it is logged. No allocation: the subscription table has a fixed
//! capacity and records are encoded into one stack buffer.

use core::fmt;

use crate::msg::{AnyMessage, MAX_PACKED_SIZE};
use crate::ulog::InfoValue;
use crate::ulog::writer::{ByteSink, UlogWriter, WriteError};
use crate::wire::{Message, WireError};

/// Most (topic, instance) pairs one log holds.
pub const MAX_SUBSCRIPTIONS: usize = 96;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FlightLogError<E> {
    Write(WriteError<E>),
    Encode(WireError),
    /// More than [`MAX_SUBSCRIPTIONS`] topic instances.
    TooManySubscriptions,
    /// The topic is not one the message type is carried on.
    WrongTopic {
        type_name: &'static str,
        topic: &'static str,
    },
}

impl<E: fmt::Display> fmt::Display for FlightLogError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Write(e) => write!(f, "{e}"),
            Self::Encode(e) => write!(f, "{e}"),
            Self::TooManySubscriptions => write!(f, "more than {MAX_SUBSCRIPTIONS} topic instances in one log"),
            Self::WrongTopic { type_name, topic } => write!(f, "{type_name} is not carried on topic {topic}"),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> core::error::Error for FlightLogError<E> {}

impl<E> From<WriteError<E>> for FlightLogError<E> {
    fn from(e: WriteError<E>) -> Self {
        Self::Write(e)
    }
}

#[derive(Debug, Clone, Copy)]
struct Subscription {
    topic: &'static str,
    multi_id: u8,
}

/// Writes proto messages into a ULog stream.
pub struct FlightLog<S: ByteSink> {
    writer: UlogWriter<S>,
    subscriptions: heapless::Vec<Subscription, MAX_SUBSCRIPTIONS>,
}

impl<S: ByteSink> FlightLog<S> {
    /// Writes the header, the flag bits and the format of every topic.
    pub fn new(sink: S, start_timestamp_us: u64) -> Result<Self, FlightLogError<S::Error>> {
        let mut writer = UlogWriter::new(sink, start_timestamp_us)?;
        writer.flag_bits([0; 8], [0; 8], [0; 3])?;
        for formats in AnyMessage::ULOG_FORMATS {
            for format in *formats {
                writer.format(format)?;
            }
        }
        Ok(Self {
            writer,
            subscriptions: heapless::Vec::new(),
        })
    }

    /// An information key/value (`sys_name`, `ver_sw`...); before the first message it lands in the
    /// definitions section, as PX4 writes them.
    pub fn info(&mut self, key: &str, value: InfoValue<'_>) -> Result<(), FlightLogError<S::Error>> {
        Ok(self.writer.info(key, value)?)
    }

    /// A parameter value: initial before the first message, a change after it.
    pub fn parameter(&mut self, name: &str, value: InfoValue<'_>) -> Result<(), FlightLogError<S::Error>> {
        Ok(self.writer.parameter(name, value)?)
    }

    /// A logged string (level as in syslog: 0 emergency .. 7 debug).
    pub fn text(&mut self, level: u8, timestamp_us: u64, text: &str) -> Result<(), FlightLogError<S::Error>> {
        Ok(self.writer.logging(level, timestamp_us, text)?)
    }

    /// Logs a message on its type's default topic.
    pub fn log<M: Message>(&mut self, message: &M, multi_id: u8) -> Result<(), FlightLogError<S::Error>> {
        self.log_on(M::topic(), message, multi_id)
    }

    /// Logs a message on one of the topics its type is carried on (e.g. `vehicle_mocap_odometry`).
    pub fn log_on<M: Message>(
        &mut self,
        topic: &'static str,
        message: &M,
        multi_id: u8,
    ) -> Result<(), FlightLogError<S::Error>> {
        if !M::TOPICS.contains(&topic) {
            return Err(FlightLogError::WrongTopic {
                type_name: M::TYPE_NAME,
                topic,
            });
        }
        let msg_id = self.subscribe(topic, multi_id)?;
        let mut record = [0u8; MAX_PACKED_SIZE];
        let len = message.encode_ulog(&mut record).map_err(FlightLogError::Encode)?;
        Ok(self.writer.data(msg_id, &record[..len])?)
    }

    /// Logs any message on its type's default topic.
    pub fn log_any(&mut self, message: &AnyMessage, multi_id: u8) -> Result<(), FlightLogError<S::Error>> {
        self.log_any_on(message.topic(), message, multi_id)
    }

    /// Logs any message on one of the topics its type is carried on.
    pub fn log_any_on(
        &mut self,
        topic: &'static str,
        message: &AnyMessage,
        multi_id: u8,
    ) -> Result<(), FlightLogError<S::Error>> {
        if AnyMessage::type_of_topic(topic) != Some(message.type_name()) {
            return Err(FlightLogError::WrongTopic {
                type_name: message.type_name(),
                topic,
            });
        }
        let msg_id = self.subscribe(topic, multi_id)?;
        let mut record = [0u8; MAX_PACKED_SIZE];
        let len = message.encode_ulog(&mut record).map_err(FlightLogError::Encode)?;
        Ok(self.writer.data(msg_id, &record[..len])?)
    }

    /// Writes a dropout record: the logger lost this much data.
    pub fn dropout(&mut self, duration_ms: u16) -> Result<(), FlightLogError<S::Error>> {
        Ok(self.writer.dropout(duration_ms)?)
    }

    /// Bytes written so far.
    pub fn bytes_written(&self) -> u64 {
        self.writer.bytes_written()
    }

    pub fn into_inner(self) -> S {
        self.writer.into_inner()
    }

    /// The sink, e.g. to drain a buffer into a file between messages.
    pub fn sink_mut(&mut self) -> &mut S {
        self.writer.sink_mut()
    }

    fn subscribe(&mut self, topic: &'static str, multi_id: u8) -> Result<u16, FlightLogError<S::Error>> {
        if let Some(index) = self
            .subscriptions
            .iter()
            .position(|s| s.topic == topic && s.multi_id == multi_id)
        {
            return Ok(index as u16);
        }
        let msg_id = self.subscriptions.len() as u16;
        self.subscriptions
            .push(Subscription { topic, multi_id })
            .map_err(|_| FlightLogError::TooManySubscriptions)?;
        self.writer.add_logged(msg_id, multi_id, topic)?;
        Ok(msg_id)
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::msg::{FlightPhase, VehicleOdometry};
    use crate::ulog::file::UlogFile;
    use std::string::String;
    use std::vec::Vec;

    #[test]
    fn logged_messages_read_back_by_topic_and_instance() {
        let mut log = FlightLog::new(Vec::new(), 1_000).unwrap();
        log.info("sys_name", InfoValue::Chars(b"slung")).unwrap();
        for i in 0..3u8 {
            let odometry = VehicleOdometry {
                timestamp: 2_000 + u64::from(i),
                position: [f32::from(i), 0.0, -1.0],
                ..Default::default()
            };
            log.log(&odometry, i).unwrap();
            if i == 2 {
                // The untyped path takes the same topics.
                log.log_any_on("vehicle_mocap_odometry", &AnyMessage::VehicleOdometry(odometry), 0)
                    .unwrap();
            } else {
                log.log_on("vehicle_mocap_odometry", &odometry, 0).unwrap();
            }
        }
        log.log(
            &FlightPhase {
                timestamp: 3_000,
                phase: FlightPhase::PHASE_HOVER,
                ..Default::default()
            },
            0,
        )
        .unwrap();
        assert!(matches!(
            log.log_on("flight_phase_typo", &FlightPhase::default(), 0),
            Err(FlightLogError::WrongTopic { .. })
        ));
        assert!(matches!(
            log.log_any_on(
                "vehicle_mocap_odometry",
                &AnyMessage::FlightPhase(FlightPhase::default()),
                0
            ),
            Err(FlightLogError::WrongTopic { .. })
        ));
        let bytes = log.into_inner();
        let file = UlogFile::parse(&bytes).unwrap();
        let mut topics: Vec<(String, u8, usize)> = file
            .datasets
            .iter()
            .map(|d| (d.name.clone(), d.multi_id, d.len()))
            .collect();
        topics.sort();
        assert_eq!(
            topics,
            [
                ("flight_phase".into(), 0, 1),
                ("vehicle_mocap_odometry".into(), 0, 3),
                ("vehicle_odometry".into(), 0, 1),
                ("vehicle_odometry".into(), 1, 1),
                ("vehicle_odometry".into(), 2, 1),
            ]
        );
    }
}
