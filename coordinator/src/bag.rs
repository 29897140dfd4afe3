//! Recording a distributed run to MCAP as rosbag2 writes it: one channel per topic, `ros2msg`
//! schemas (the `.msg` text), `cdr` message encoding (little-endian CDR with its 4-byte
//! encapsulation header, the bytes DDS carries). Foxglove, PlotJuggler and `ros2 bag` open it.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use serde::Serialize;

pub struct Bag {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, u16>,
    sequence: u32,
    pub messages: u64,
}

fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// Little-endian CDR with the encapsulation header (CDR_LE = 0x0001, options 0).
pub fn cdr<M: Serialize>(msg: &M) -> Result<Vec<u8>> {
    let body = nash_msgs::rustdds::cdr_encoding::to_vec::<M, byteorder::LittleEndian>(msg).map_err(|e| anyhow!("CDR serialisation: {e}"))?;
    let mut v = Vec::with_capacity(body.len() + 4);
    v.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
    v.extend_from_slice(&body);
    Ok(v)
}

impl Bag {
    pub fn create(path: &Path) -> Result<Bag> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let file = File::create(path).with_context(|| format!("creating the recording {}", path.display()))?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("nash_coordinator ", env!("CARGO_PKG_VERSION")))
            .compression(None)
            .create(BufWriter::new(file))
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(Bag { path: path.to_path_buf(), writer, schemas: HashMap::new(), channels: HashMap::new(), sequence: 0, messages: 0 })
    }

    /// Records `msg` as published on `topic` with ROS type `type_name` (for example
    /// `nash_msgs/msg/Estimates`).
    pub fn record<M: Serialize>(&mut self, topic: &str, type_name: &'static str, msg: &M) -> Result<()> {
        let channel = match self.channels.get(topic) {
            Some(&c) => c,
            None => {
                let schema = match self.schemas.get(type_name) {
                    Some(&s) => s,
                    None => {
                        let text = nash_msgs::ros2msg_schema(type_name).ok_or_else(|| anyhow!("no schema for {type_name}"))?;
                        let s = self.writer.add_schema(type_name, "ros2msg", text.as_bytes())?;
                        self.schemas.insert(type_name, s);
                        s
                    }
                };
                let mut meta = BTreeMap::new();
                meta.insert(
                    "offered_qos_profiles".to_string(),
                    "- history: 1\n  depth: 16\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false\n".to_string(),
                );
                let c = self.writer.add_channel(schema, topic, "cdr", &meta)?;
                self.channels.insert(topic.to_string(), c);
                c
            }
        };
        let data = cdr(msg)?;
        let t = now_ns();
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&mcap::records::MessageHeader { channel_id: channel, sequence: self.sequence, log_time: t, publish_time: t }, &data)?;
        self.messages += 1;
        Ok(())
    }

    pub fn finish(mut self) -> Result<PathBuf> {
        self.writer.finish().with_context(|| format!("finishing {}", self.path.display()))?;
        Ok(self.path)
    }
}
