//! Recording a distributed run to MCAP as rosbag2 writes it: one channel per topic, `ros2msg`
//! schemas (the `.msg` text), `cdr` message encoding (little-endian CDR with its 4-byte
//! encapsulation header, the bytes DDS carries), each channel with the QoS its writer offers,
//! chunks compressed with zstd (as `ros2 bag record --storage-preset-profile zstd_fast`), and at
//! the end the `rosbag2` metadata record (the bag's `metadata.yaml`, version 9, as Kilted's
//! rosbag2_storage_mcap writes it). Foxglove, PlotJuggler and `ros2 bag` open it.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use serde::Serialize;

use nash_msgs::ros2_client::qos::{History, Reliability};
use nash_msgs::Traffic;

/// The zstd level of the chunks: 1, zstd's fastest, as rosbag2's `zstd_fast` preset. The
/// recording is compressed on the coordinator's thread, between rounds.
const ZSTD_LEVEL: u32 = 1;

/// The version of rosbag2's metadata we write (the one of Jazzy and Kilted: QoS as a list,
/// policies by name).
const ROSBAG2_METADATA_VERSION: u32 = 9;

struct Channel {
    id: u16,
    topic: String,
    type_name: &'static str,
    qos: Qos,
    messages: u64,
}

pub struct Bag {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, usize>,
    /// In the order of their first message.
    channel_list: Vec<Channel>,
    sequence: u32,
    first_ns: Option<u64>,
    last_ns: u64,
    pub messages: u64,
}

fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// The message's bytes as the recording stores them (`nash_msgs::cdr`: CDR with its
/// encapsulation header, the bytes DDS carries).
pub fn cdr<M: Serialize>(msg: &M) -> Result<Vec<u8>> {
    nash_msgs::cdr(msg).map_err(|e| anyhow!(e))
}

/// A writer's QoS as rosbag2 records it (`offered_qos_profiles`): volatile, keep last `depth`,
/// no deadline, lifespan or lease (DDS's infinite).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Qos {
    depth: usize,
    reliable: bool,
}

/// The QoS our nodes publish a message type with (`nash_msgs::qos`, on both ends).
fn offered_qos(type_name: &str) -> Qos {
    let traffic = match type_name {
        "nash_msgs/msg/RunStatus" => Traffic::Status,
        "nash_msgs/msg/Join" => Traffic::Join,
        "rosgraph_msgs/msg/Clock" => Traffic::Clock,
        _ => Traffic::Round,
    };
    let q = nash_msgs::qos(traffic);
    let depth = match q.history {
        History::KeepLast { depth } => depth.max(1),
        History::KeepAll => 1,
    };
    Qos { depth, reliable: matches!(q.reliability, Reliability::Reliable { .. }) }
}

/// rmw's "infinite" duration, as rosbag2 writes it.
#[derive(Serialize)]
struct RmwTime {
    sec: i64,
    nsec: u32,
}
const INFINITE: RmwTime = RmwTime { sec: 9_223_372_036, nsec: 854_775_807 };

#[derive(Serialize)]
struct QosYaml {
    history: &'static str,
    depth: usize,
    reliability: &'static str,
    durability: &'static str,
    deadline: RmwTime,
    lifespan: RmwTime,
    liveliness: &'static str,
    liveliness_lease_duration: RmwTime,
    avoid_ros_namespace_conventions: bool,
}

impl Qos {
    fn yaml(self) -> QosYaml {
        QosYaml {
            history: "keep_last",
            depth: self.depth,
            reliability: if self.reliable { "reliable" } else { "best_effort" },
            durability: "volatile",
            deadline: INFINITE,
            lifespan: INFINITE,
            liveliness: "automatic",
            liveliness_lease_duration: INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

// rosbag2's BagMetadata (rosbag2_storage/yaml.hpp), the fields it reads for version 9.
#[derive(Serialize)]
struct Nanoseconds {
    nanoseconds: u64,
}
#[derive(Serialize)]
struct SinceEpoch {
    nanoseconds_since_epoch: u64,
}
#[derive(Serialize)]
struct TopicMetadata {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    serialization_format: &'static str,
    offered_qos_profiles: Vec<QosYaml>,
    type_description_hash: String,
}
#[derive(Serialize)]
struct TopicInformation {
    topic_metadata: TopicMetadata,
    message_count: u64,
}
#[derive(Serialize)]
struct FileInformation {
    path: String,
    starting_time: SinceEpoch,
    duration: Nanoseconds,
    message_count: u64,
}
#[derive(Serialize)]
struct BagMetadata {
    version: u32,
    storage_identifier: &'static str,
    duration: Nanoseconds,
    starting_time: SinceEpoch,
    message_count: u64,
    topics_with_message_count: Vec<TopicInformation>,
    compression_format: &'static str,
    compression_mode: &'static str,
    relative_file_paths: Vec<String>,
    files: Vec<FileInformation>,
    custom_data: BTreeMap<String, String>,
    ros_distro: &'static str,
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
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(ZSTD_LEVEL)
            .create(BufWriter::new(file))
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(Bag {
            path: path.to_path_buf(),
            writer,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            channel_list: Vec::new(),
            sequence: 0,
            first_ns: None,
            last_ns: 0,
            messages: 0,
        })
    }

    /// Records `msg` as published on `topic` with ROS type `type_name` (for example
    /// `nash_msgs/msg/Estimates`).
    pub fn record<M: Serialize>(&mut self, topic: &str, type_name: &'static str, msg: &M) -> Result<()> {
        let k = match self.channels.get(topic) {
            Some(&k) => k,
            None => self.add_channel(topic, type_name)?,
        };
        let data = cdr(msg)?;
        let t = now_ns().max(self.last_ns);
        self.first_ns.get_or_insert(t);
        self.last_ns = t;
        self.sequence = self.sequence.wrapping_add(1);
        let channel = &mut self.channel_list[k];
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel.id,
                sequence: self.sequence,
                log_time: t,
                publish_time: t,
            },
            &data,
        )?;
        channel.messages += 1;
        self.messages += 1;
        Ok(())
    }

    fn add_channel(&mut self, topic: &str, type_name: &'static str) -> Result<usize> {
        let schema = match self.schemas.get(type_name) {
            Some(&s) => s,
            None => {
                let text = nash_msgs::ros2msg_schema(type_name).ok_or_else(|| anyhow!("no schema for {type_name}"))?;
                let s = self.writer.add_schema(type_name, "ros2msg", text.as_bytes())?;
                self.schemas.insert(type_name, s);
                s
            }
        };
        let qos = offered_qos(type_name);
        let mut meta = BTreeMap::new();
        meta.insert("offered_qos_profiles".to_string(), serde_norway::to_string(&[qos.yaml()])?);
        let id = self.writer.add_channel(schema, topic, "cdr", &meta)?;
        self.channel_list.push(Channel { id, topic: topic.to_string(), type_name, qos, messages: 0 });
        self.channels.insert(topic.to_string(), self.channel_list.len() - 1);
        Ok(self.channel_list.len() - 1)
    }

    /// The `serialized_metadata` of the `rosbag2` metadata record: what `ros2 bag info` shows.
    fn rosbag2_metadata(&self) -> Result<String> {
        let start = self.first_ns.unwrap_or(0);
        let duration = self.last_ns.saturating_sub(start);
        let file = self.path.file_name().map_or_else(String::new, |f| f.to_string_lossy().into_owned());
        let topics = self
            .channel_list
            .iter()
            .map(|c| TopicInformation {
                topic_metadata: TopicMetadata {
                    name: c.topic.clone(),
                    type_name: c.type_name.to_string(),
                    serialization_format: "cdr",
                    offered_qos_profiles: vec![c.qos.yaml()],
                    type_description_hash: String::new(),
                },
                message_count: c.messages,
            })
            .collect();
        let m = BagMetadata {
            version: ROSBAG2_METADATA_VERSION,
            storage_identifier: "mcap",
            duration: Nanoseconds { nanoseconds: duration },
            starting_time: SinceEpoch { nanoseconds_since_epoch: start },
            message_count: self.messages,
            topics_with_message_count: topics,
            // rosbag2's own (file or message) compression: none; MCAP compresses the chunks.
            compression_format: "",
            compression_mode: "",
            relative_file_paths: vec![file.clone()],
            files: vec![FileInformation {
                path: file,
                starting_time: SinceEpoch { nanoseconds_since_epoch: start },
                duration: Nanoseconds { nanoseconds: duration },
                message_count: self.messages,
            }],
            custom_data: BTreeMap::new(),
            ros_distro: "kilted",
        };
        Ok(serde_norway::to_string(&m)?)
    }

    pub fn finish(mut self) -> Result<PathBuf> {
        let serialized = self.rosbag2_metadata()?;
        let metadata = mcap::records::Metadata {
            name: "rosbag2".into(),
            metadata: BTreeMap::from([("serialized_metadata".to_string(), serialized)]),
        };
        self.writer
            .write_metadata(&metadata)
            .with_context(|| format!("writing the metadata of {}", self.path.display()))?;
        self.writer.finish().with_context(|| format!("finishing {}", self.path.display()))?;
        Ok(self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(path: &Path) -> Vec<u8> {
        std::fs::read(path).unwrap()
    }

    #[test]
    fn a_recording_is_compressed_has_the_rosbag2_metadata_and_reads_back() {
        let dir = std::env::temp_dir().join(format!("nash-bag-{}", std::process::id()));
        let path = dir.join("t.mcap");
        let mut bag = Bag::create(&path).unwrap();
        for k in 0..2000u32 {
            bag.record("/clock", "rosgraph_msgs/msg/Clock", &nash_msgs::Clock::from_seconds(k as f64 * 0.01)).unwrap();
        }
        bag.finish().unwrap();
        let bytes = read(&path);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert!(!summary.chunk_indexes.is_empty());
        for c in &summary.chunk_indexes {
            assert_eq!(c.compression, "zstd");
            assert!(c.compressed_size < c.uncompressed_size);
        }
        assert_eq!(summary.stats.as_ref().unwrap().message_count, 2000);
        let ch = summary.channels.values().next().unwrap();
        assert!(ch.metadata["offered_qos_profiles"].contains("reliability: best_effort"), "{:?}", ch.metadata);
        // Every message decodes back to what was recorded.
        let mut n = 0;
        for (k, m) in mcap::MessageStream::new(&bytes).unwrap().enumerate() {
            let m = m.unwrap();
            let want = cdr(&nash_msgs::Clock::from_seconds(k as f64 * 0.01)).unwrap();
            assert_eq!(&m.data[..], &want[..]);
            n += 1;
        }
        assert_eq!(n, 2000);
        // The rosbag2 metadata record, with the counts.
        assert_eq!(summary.metadata_indexes.len(), 1);
        let idx = &summary.metadata_indexes[0];
        assert_eq!(idx.name, "rosbag2");
        let rec = mcap::read::metadata(&bytes, idx).unwrap();
        let yaml: serde_norway::Value = serde_norway::from_str(&rec.metadata["serialized_metadata"]).unwrap();
        assert_eq!(yaml["version"].as_u64(), Some(9));
        assert_eq!(yaml["storage_identifier"].as_str(), Some("mcap"));
        assert_eq!(yaml["message_count"].as_u64(), Some(2000));
        let t = &yaml["topics_with_message_count"][0];
        assert_eq!(t["topic_metadata"]["name"].as_str(), Some("/clock"));
        assert_eq!(t["topic_metadata"]["type"].as_str(), Some("rosgraph_msgs/msg/Clock"));
        assert_eq!(t["topic_metadata"]["offered_qos_profiles"][0]["reliability"].as_str(), Some("best_effort"));
        assert_eq!(t["message_count"].as_u64(), Some(2000));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_offered_qos_is_the_publishers() {
        assert!(offered_qos("nash_msgs/msg/RunStatus").reliable);
        assert_eq!(offered_qos("nash_msgs/msg/Join").depth, nash_msgs::JOIN_DEPTH);
        assert!(!offered_qos("rosgraph_msgs/msg/Clock").reliable);
    }
}
