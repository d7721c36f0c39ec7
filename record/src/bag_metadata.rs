//! The bag's `metadata.yaml`, as ROS 2 Jazzy's rosbag2 writes and reads it.
//!
//! A run directory is a rosbag2 bag: its MCAP files (`recording.mcap`, then `recording.2.mcap`,
//! … after a recorder restart: parts of one bag, listed in order) and `metadata.yaml`, which
//! says which files make the bag, which topics it holds and how many messages each has. This
//! module writes that file ([`BagMetadata::to_yaml`], [`BagMetadata::write`]), reads it back
//! ([`BagMetadata::from_yaml`], [`BagMetadata::read`]) and rebuilds it from the MCAP files
//! alone ([`from_mcap_files`]) for the repair of a killed recorder's run.
//!
//! The format is rosbag2's metadata version 9 (`rosbag2_storage/yaml.hpp`, Jazzy), key for key
//! and in yaml-cpp's layout: `version`, `storage_identifier` (`mcap`), the bag's `duration`,
//! `starting_time` and `message_count`, `topics_with_message_count` (each topic's
//! `topic_metadata` — `name`, `type`, `serialization_format` (`cdr`), `offered_qos_profiles`
//! (since version 9 a YAML list, no longer a YAML string inside YAML), `type_description_hash`
//! — and its `message_count`), `compression_format` and `compression_mode` (empty: not
//! compressed), `relative_file_paths`, `files` (each file's `path`, `starting_time`,
//! `duration` and `message_count`), `custom_data` (string to string; `~` when empty) and
//! `ros_distro` (`jazzy`). A test writes a bag with the Python `rosbags` writer and compares.
//!
//! Derived figures are rosbag2's: the bag starts at its earliest message and lasts until its
//! latest one; a bag or a file without messages starts at `i64::MAX` ns and lasts 0 ns, as
//! rosbag2's writer (and rosbags') leave it. The message count is the sum of the topics'.
//!
//! Offered QoS: what rosbag2 Jazzy records for a publisher with the default profile, as the
//! default middleware (Fast DDS) reports it through discovery: history `unknown` and depth 0
//! (history is not part of DDS discovery data), reliable, volatile, infinite deadline, lifespan
//! and lease (`RMW_DURATION_INFINITE`), automatic liveliness. `/tf_static` is offered transient
//! local, as tf2's static broadcaster offers it, so a player republishes it latched (a player
//! copies the recorded reliability and durability and sets its own history). The MCAP
//! channels must carry the same profile in their `offered_qos_profiles` metadata
//! ([`offered_qos_profiles_yaml`]): readers match a channel to its `metadata.yaml` topic by it.
//!
//! `type_description_hash` is written as given: either the type's exact `RIHS01_…` hash or
//! empty. rosbag2 Jazzy records the hash its publishers announce and writes an empty one when
//! it cannot tell; nothing in its reader or player needs it. The `rosbags` reader checks a
//! non-empty hash against the type definition in the file and refuses the bag if they differ.
//! The recorder gives every channel its type's hash (`topic_type_hash` in the channel's
//! metadata, as rosbag2's MCAP storage keeps it; computed by `ros2::type_hash`), so the
//! `metadata.yaml` written from the files carries it.
//!
//! Parsing uses `yaml-rust2`'s parser; the emitter is the fixed layout above, written by hand.
//! Strings are written plain where that cannot be read back as anything but that string, and
//! double-quoted otherwise (a string such as `0.001` is quoted: YAML readers read it plain as a
//! number).

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{self, BufReader, Read, Seek, SeekFrom, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
use yaml_rust2::scanner::{Marker, TScalarStyle};

/// The file name of a bag's metadata in its directory.
pub const METADATA_FILE: &str = "metadata.yaml";
/// The rosbag2 metadata version this module writes and reads (Jazzy's).
pub const VERSION: u64 = 9;
/// rosbag2's `storage_identifier` of an MCAP bag.
pub const STORAGE_IDENTIFIER: &str = "mcap";
/// The ROS distribution written in `ros_distro`.
pub const ROS_DISTRO: &str = "jazzy";
/// Every topic's `serialization_format` (the MCAP channels' `message_encoding`).
pub const SERIALIZATION_FORMAT: &str = "cdr";
/// The topic whose publishers offer transient-local durability (tf2's static broadcaster).
pub const TF_STATIC_TOPIC: &str = "/tf_static";
/// The starting time rosbag2 writes for a bag or a file without messages
/// (`std::chrono::nanoseconds::max()`).
pub const EMPTY_STARTING_TIME_NS: u64 = i64::MAX as u64;
/// The MCAP channel metadata key of a topic's offered QoS (rosbag2_storage_mcap).
pub const CHANNEL_QOS_KEY: &str = "offered_qos_profiles";
/// The MCAP channel metadata key of a topic's type description hash (rosbag2_storage_mcap).
pub const CHANNEL_TYPE_HASH_KEY: &str = "topic_type_hash";

/// Deepest nesting accepted in `metadata.yaml` (the format needs 7).
const MAX_DEPTH: usize = 32;

/// One topic of the bag.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TopicInfo {
    /// The topic's name, e.g. `/robot/1/state`.
    pub name: String,
    /// Its message type, e.g. `cotransport_msgs/msg/RobotState`.
    pub type_name: String,
    /// How many messages of the topic the bag holds, over all its files.
    pub message_count: u64,
    /// The type's `RIHS01_…` hash, or empty when not known.
    pub type_description_hash: String,
}

/// One MCAP file of the bag.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BagFile {
    /// Its name in the bag directory, e.g. `recording.mcap`.
    pub path: String,
    /// Log time of its earliest message [ns]; [`EMPTY_STARTING_TIME_NS`] without messages.
    pub starting_time_ns: u64,
    /// From its earliest to its latest message's log time [ns].
    pub duration_ns: u64,
    /// How many messages it holds.
    pub message_count: u64,
}

/// The content of a bag's `metadata.yaml`: its files in order, its topics and its custom data.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BagMetadata {
    /// The bag's MCAP files, in the order readers play them.
    pub files: Vec<BagFile>,
    /// Its topics (each name once).
    pub topics: Vec<TopicInfo>,
    /// `custom_data`: free key–value pairs (each key once), in the order written.
    pub custom_data: Vec<(String, String)>,
}

/// What can go wrong writing, reading or rebuilding a bag's metadata.
#[derive(Debug, thiserror::Error)]
pub enum BagMetadataError {
    /// A file or directory could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// The text is not YAML, or uses YAML this format never has (aliases, several documents).
    #[error("metadata.yaml is not valid YAML: {0}")]
    Yaml(String),
    /// A key is missing or its value has the wrong kind.
    #[error("metadata.yaml: {path}: {problem}")]
    Field {
        /// Where, e.g. `rosbag2_bagfile_information.files[0].path`.
        path: String,
        /// What is wrong.
        problem: String,
    },
    /// A metadata version other than [`VERSION`].
    #[error("metadata.yaml has rosbag2 metadata version {found}; this reads version {VERSION} (ROS 2 Jazzy)")]
    Version {
        /// The version found.
        found: u64,
    },
    /// A value this module cannot represent (another storage, compression, QoS, encoding).
    #[error("metadata.yaml: {path}: {found:?} is not supported (expected {expected})")]
    Unsupported {
        /// Where.
        path: String,
        /// The value found.
        found: String,
        /// What this module writes there.
        expected: String,
    },
    /// Two figures that must agree do not.
    #[error("metadata.yaml: {what}: {stored} written, but {derived} from the rest")]
    Inconsistent {
        /// Which figure.
        what: String,
        /// The figure as written.
        stored: u64,
        /// The figure from the topics or files.
        derived: u64,
    },
    /// A bag file name that is not a plain file name in the bag directory.
    #[error("bag file name {0:?} is not a plain file name in the bag directory")]
    BadFilePath(String),
    /// A topic listed twice.
    #[error("topic {0:?} is listed twice")]
    DuplicateTopic(String),
    /// A `custom_data` key listed twice.
    #[error("custom_data key {0:?} is listed twice")]
    DuplicateCustomKey(String),
    /// A sum does not fit in 64 bits.
    #[error("{0} does not fit in 64 bits")]
    Overflow(String),
    /// An MCAP file could not be read.
    #[error("{}: {context}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What was being read.
        context: &'static str,
        /// The error.
        source: mcap::McapError,
    },
    /// An MCAP channel this module cannot describe in `metadata.yaml`.
    #[error("{}: topic {topic:?}: {problem}", path.display())]
    Channel {
        /// The file.
        path: PathBuf,
        /// The channel's topic.
        topic: String,
        /// What is wrong.
        problem: String,
    },
}

impl BagMetadata {
    /// Log time of the bag's earliest message [ns] (the earliest of its files' starting times);
    /// [`EMPTY_STARTING_TIME_NS`] when it has no message.
    pub fn starting_time_ns(&self) -> u64 {
        self.files
            .iter()
            .filter(|f| f.message_count > 0)
            .map(|f| f.starting_time_ns)
            .min()
            .unwrap_or(EMPTY_STARTING_TIME_NS)
    }

    /// From the bag's earliest to its latest message's log time [ns]; 0 when it has no message.
    pub fn duration_ns(&self) -> u64 {
        let start = self.starting_time_ns();
        self.files
            .iter()
            .filter(|f| f.message_count > 0)
            .map(|f| f.starting_time_ns.saturating_add(f.duration_ns).saturating_sub(start))
            .max()
            .unwrap_or(0)
    }

    /// The bag's message count: the sum of its topics' (as rosbag2 writes it).
    pub fn message_count(&self) -> u64 {
        self.topics.iter().fold(0u64, |n, t| n.saturating_add(t.message_count))
    }

    /// `metadata.yaml`'s text, in the layout rosbag2 (yaml-cpp) writes it.
    pub fn to_yaml(&self) -> String {
        let mut y = String::with_capacity(self.topics.len().saturating_mul(900).saturating_add(1024));
        y.push_str("rosbag2_bagfile_information:\n");
        let _ = write!(y, "  version: {VERSION}\n  storage_identifier: {STORAGE_IDENTIFIER}\n");
        let _ = write!(y, "  duration:\n    nanoseconds: {}\n", self.duration_ns());
        let _ = write!(y, "  starting_time:\n    nanoseconds_since_epoch: {}\n", self.starting_time_ns());
        let _ = writeln!(y, "  message_count: {}", self.message_count());
        y.push_str("  topics_with_message_count:");
        if self.topics.is_empty() {
            y.push_str("\n    []");
        }
        for t in &self.topics {
            y.push_str("\n    - topic_metadata:\n        name: ");
            push_scalar(&mut y, &t.name);
            y.push_str("\n        type: ");
            push_scalar(&mut y, &t.type_name);
            let _ = write!(y, "\n        serialization_format: {SERIALIZATION_FORMAT}\n        offered_qos_profiles:");
            for line in offered_qos_profiles_yaml(&t.name).lines() {
                y.push_str("\n          ");
                y.push_str(line);
            }
            y.push_str("\n        type_description_hash: ");
            push_scalar(&mut y, &t.type_description_hash);
            let _ = write!(y, "\n      message_count: {}", t.message_count);
        }
        y.push_str("\n  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:");
        if self.files.is_empty() {
            y.push_str("\n    []");
        }
        for f in &self.files {
            y.push_str("\n    - ");
            push_scalar(&mut y, &f.path);
        }
        y.push_str("\n  files:");
        if self.files.is_empty() {
            y.push_str("\n    []");
        }
        for f in &self.files {
            y.push_str("\n    - path: ");
            push_scalar(&mut y, &f.path);
            let _ = write!(
                y,
                "\n      starting_time:\n        nanoseconds_since_epoch: {}\n      duration:\n        nanoseconds: {}\n      \
                 message_count: {}",
                f.starting_time_ns, f.duration_ns, f.message_count
            );
        }
        y.push_str("\n  custom_data:");
        if self.custom_data.is_empty() {
            y.push_str(" ~");
        }
        for (k, v) in &self.custom_data {
            y.push_str("\n    ");
            push_scalar(&mut y, k);
            y.push_str(": ");
            push_scalar(&mut y, v);
        }
        let _ = write!(y, "\n  ros_distro: {ROS_DISTRO}");
        y
    }

    /// Reads `metadata.yaml`'s text: version 9, MCAP storage, not compressed, CDR topics with
    /// the QoS this module writes; the figures written (bag duration, starting time, message
    /// count, file list) must agree with the topics and files, and file names must be plain
    /// names in the bag directory. `ros_distro` may be any string.
    pub fn from_yaml(text: &str) -> Result<Self, BagMetadataError> {
        let root = parse(text)?;
        let info = field(map_of(&root, "")?, "rosbag2_bagfile_information", "")?;
        let p = "rosbag2_bagfile_information";
        let info = map_of(info, p)?;

        let version = u64_of(field(info, "version", p)?, &format!("{p}.version"))?;
        if version != VERSION {
            return Err(BagMetadataError::Version { found: version });
        }
        expect_str(info, "storage_identifier", p, STORAGE_IDENTIFIER)?;
        expect_str(info, "compression_format", p, "")?;
        expect_str(info, "compression_mode", p, "")?;
        let ros_distro = field(info, "ros_distro", p)?;
        str_of(ros_distro, &format!("{p}.ros_distro"))?;

        let topics = topics_from_yaml(info, p)?;

        let files = files_from_yaml(info, p)?;

        let cp = format!("{p}.custom_data");
        let mut custom_data: Vec<(String, String)> = Vec::new();
        match field(info, "custom_data", p)? {
            n if n.is_null() => {}
            Node::Map(entries) => {
                for (k, v) in entries {
                    let v = str_of(v, &format!("{cp}.{k}"))?;
                    custom_data.push((k.clone(), v));
                }
            }
            other => {
                return Err(BagMetadataError::Field {
                    path: cp,
                    problem: format!("expected a mapping or ~, found {}", other.describe()),
                })
            }
        }

        let meta = BagMetadata { files, topics, custom_data };
        let stored_count = u64_of(field(info, "message_count", p)?, &format!("{p}.message_count"))?;
        let topic_sum = checked_sum(meta.topics.iter().map(|t| t.message_count), "the topics' message count")?;
        let file_sum = checked_sum(meta.files.iter().map(|f| f.message_count), "the files' message count")?;
        let stored_start = nested_u64(info, "starting_time", "nanoseconds_since_epoch", p)?;
        let stored_duration = nested_u64(info, "duration", "nanoseconds", p)?;
        for (what, stored, derived) in [
            ("message_count (the sum of the topics')", stored_count, topic_sum),
            ("message_count (the sum of the files')", stored_count, file_sum),
            ("starting_time (the earliest file's)", stored_start, meta.starting_time_ns()),
            ("duration (to the end of the latest file)", stored_duration, meta.duration_ns()),
        ] {
            if stored != derived {
                return Err(BagMetadataError::Inconsistent { what: what.into(), stored, derived });
            }
        }
        Ok(meta)
    }

    /// Writes `dir/metadata.yaml` atomically: to `metadata.yaml.tmp`, synced, then renamed over
    /// it (and the directory synced), so a reader never sees half a file. Refuses file names
    /// that are not plain names in the directory and topics or custom keys listed twice.
    pub fn write(&self, dir: &Path) -> Result<(), BagMetadataError> {
        for f in &self.files {
            check_file_name(&f.path)?;
        }
        for (i, t) in self.topics.iter().enumerate() {
            if self.topics.iter().take(i).any(|u| u.name == t.name) {
                return Err(BagMetadataError::DuplicateTopic(t.name.clone()));
            }
        }
        for (i, (k, _)) in self.custom_data.iter().enumerate() {
            if self.custom_data.iter().take(i).any(|(l, _)| l == k) {
                return Err(BagMetadataError::DuplicateCustomKey(k.clone()));
            }
        }
        checked_sum(self.topics.iter().map(|t| t.message_count), "the topics' message count")?;
        let path = dir.join(METADATA_FILE);
        let tmp = dir.join(format!("{METADATA_FILE}.tmp"));
        let io_err = |path: &Path| {
            let path = path.to_path_buf();
            move |source| BagMetadataError::Io { path, source }
        };
        let mut file = File::create(&tmp).map_err(io_err(&tmp))?;
        file.write_all(self.to_yaml().as_bytes()).map_err(io_err(&tmp))?;
        file.sync_all().map_err(io_err(&tmp))?;
        drop(file);
        fs::rename(&tmp, &path).map_err(io_err(&path))?;
        // The rename is durable once the directory is synced.
        File::open(dir).and_then(|d| d.sync_all()).map_err(io_err(dir))?;
        Ok(())
    }

    /// Reads `dir/metadata.yaml` ([`BagMetadata::from_yaml`]).
    pub fn read(dir: &Path) -> Result<Self, BagMetadataError> {
        let path = dir.join(METADATA_FILE);
        let text = fs::read_to_string(&path).map_err(|source| BagMetadataError::Io { path, source })?;
        Self::from_yaml(&text)
    }
}

/// `relative_file_paths` and `files` of `metadata.yaml`'s `info` (at `p`): each file's path,
/// start, duration and message count; the two lists must name the same files in the same order.
fn files_from_yaml(info: &[(String, Node)], p: &str) -> Result<Vec<BagFile>, BagMetadataError> {
    let rp = format!("{p}.relative_file_paths");
    let relative: Vec<String> = seq_of(field(info, "relative_file_paths", p)?, &rp)?
        .iter()
        .enumerate()
        .map(|(i, n)| str_of(n, &format!("{rp}[{i}]")))
        .collect::<Result<_, _>>()?;
    let fp = format!("{p}.files");
    let mut files = Vec::new();
    for (i, f) in seq_of(field(info, "files", p)?, &fp)?.iter().enumerate() {
        let fp = format!("{fp}[{i}]");
        let f = map_of(f, &fp)?;
        let path = str_of(field(f, "path", &fp)?, &format!("{fp}.path"))?;
        check_file_name(&path)?;
        let starting_time_ns = nested_u64(f, "starting_time", "nanoseconds_since_epoch", &fp)?;
        let duration_ns = nested_u64(f, "duration", "nanoseconds", &fp)?;
        let message_count = u64_of(field(f, "message_count", &fp)?, &format!("{fp}.message_count"))?;
        files.push(BagFile { path, starting_time_ns, duration_ns, message_count });
    }
    if relative.len() != files.len() || relative.iter().zip(&files).any(|(r, f)| *r != f.path) {
        return Err(BagMetadataError::Field {
            path: rp,
            problem: format!(
                "{relative:?} differs from the paths of `files`, {:?}",
                files.iter().map(|f| f.path.as_str()).collect::<Vec<_>>()
            ),
        });
    }
    Ok(files)
}

/// `topics_with_message_count` of `metadata.yaml`'s `info` (at `p`): each topic's name, type,
/// message count and type hash; CDR and this module's QoS, each topic once.
fn topics_from_yaml(info: &[(String, Node)], p: &str) -> Result<Vec<TopicInfo>, BagMetadataError> {
    let tp = format!("{p}.topics_with_message_count");
    let mut topics: Vec<TopicInfo> = Vec::new();
    for (i, t) in seq_of(field(info, "topics_with_message_count", p)?, &tp)?.iter().enumerate() {
        let tp = format!("{tp}[{i}]");
        let t = map_of(t, &tp)?;
        let message_count = u64_of(field(t, "message_count", &tp)?, &format!("{tp}.message_count"))?;
        let mp = format!("{tp}.topic_metadata");
        let m = map_of(field(t, "topic_metadata", &tp)?, &mp)?;
        let name = str_of(field(m, "name", &mp)?, &format!("{mp}.name"))?;
        let type_name = str_of(field(m, "type", &mp)?, &format!("{mp}.type"))?;
        expect_str(m, "serialization_format", &mp, SERIALIZATION_FORMAT)?;
        let qp = format!("{mp}.offered_qos_profiles");
        let qos = field(m, "offered_qos_profiles", &mp)?;
        seq_of(qos, &qp)?;
        let ours = offered_qos_node(&name);
        if !qos.semantic_eq(&ours) {
            return Err(BagMetadataError::Unsupported {
                path: qp,
                found: qos.brief(),
                expected: format!("rosbag2's default-publisher profile for {name}"),
            });
        }
        let hash = str_of(field(m, "type_description_hash", &mp)?, &format!("{mp}.type_description_hash"))?;
        if topics.iter().any(|t| t.name == name) {
            return Err(BagMetadataError::DuplicateTopic(name));
        }
        topics.push(TopicInfo { name, type_name, message_count, type_description_hash: hash });
    }
    Ok(topics)
}

/// The offered QoS profiles rosbag2 records for `topic`, as the YAML text (a list of one
/// profile, yaml-cpp's layout, no final newline) that `metadata.yaml` holds under
/// `offered_qos_profiles` and that the topic's MCAP channels must carry under
/// [`CHANNEL_QOS_KEY`] (rosbag2_storage_mcap writes the same text there; readers match a
/// channel to its topic by it). Reliable, volatile ([`TF_STATIC_TOPIC`]: transient local),
/// history unknown with depth 0, infinite deadline, lifespan and lease, automatic liveliness.
pub fn offered_qos_profiles_yaml(topic: &str) -> String {
    let durability = if topic == TF_STATIC_TOPIC { "transient_local" } else { "volatile" };
    // RMW_DURATION_INFINITE, as rmw reports an unset duration of a discovered endpoint.
    let infinite = "\n    sec: 9223372036\n    nsec: 854775807";
    format!(
        "- history: unknown\n  depth: 0\n  reliability: reliable\n  durability: {durability}\n  deadline:{infinite}\n  \
         lifespan:{infinite}\n  liveliness: automatic\n  liveliness_lease_duration:{infinite}\n  \
         avoid_ros_namespace_conventions: false"
    )
}

fn offered_qos_node(topic: &str) -> Node {
    // The text is this module's own and always parses.
    parse(&offered_qos_profiles_yaml(topic)).unwrap_or(Node::Seq(Vec::new()))
}

/// Builds the metadata of a bag from its MCAP files alone (reads each file's summary, or
/// streams it if the summary is missing): topics with counts (channel topic, schema name as
/// type), files with times and counts. Used by the repair of a killed recorder's run.
///
/// `files` are names in `dir`, in play order. Topics are listed in the order they first appear
/// (by file, then channel id); a topic's type and its `topic_type_hash` channel metadata (the
/// type description hash; empty when absent) must agree over all files. Every channel must be
/// CDR, have a schema and carry [`offered_qos_profiles_yaml`]'s profile, since that is what
/// `metadata.yaml` will say of it. A file that cannot be read whole (a killed recorder's file
/// before its repair) is an error: its metadata would disagree with what readers find.
/// `custom_data` is left empty for the caller to fill.
pub fn from_mcap_files(dir: &Path, files: &[String]) -> Result<BagMetadata, BagMetadataError> {
    let mut meta = BagMetadata::default();
    for name in files {
        check_file_name(name)?;
        let path = dir.join(name);
        let io_err = |source| BagMetadataError::Io { path: path.clone(), source };
        let mut file = File::open(&path).map_err(io_err)?;
        let content = match read_summary(&mut file) {
            Ok(Some(summary)) if summary.stats.is_some() => from_summary(&path, &summary)?,
            _ => {
                file.seek(SeekFrom::Start(0)).map_err(io_err)?;
                from_stream(&path, BufReader::new(file))?
            }
        };
        for (channel, count) in content.channels {
            let (type_name, hash) = describe_channel(&path, &channel)?;
            match meta.topics.iter_mut().find(|t| t.name == channel.topic) {
                Some(t) => {
                    if t.type_name != type_name {
                        return Err(BagMetadataError::Channel {
                            path,
                            topic: channel.topic.clone(),
                            problem: format!("type {type_name} here, {} in an earlier file or channel", t.type_name),
                        });
                    }
                    if !hash.is_empty() {
                        if t.type_description_hash.is_empty() {
                            t.type_description_hash = hash;
                        } else if t.type_description_hash != hash {
                            return Err(BagMetadataError::Channel {
                                path,
                                topic: channel.topic.clone(),
                                problem: format!(
                                    "type hash {hash} here, {} in an earlier file or channel",
                                    t.type_description_hash
                                ),
                            });
                        }
                    }
                    t.message_count = t
                        .message_count
                        .checked_add(count)
                        .ok_or_else(|| BagMetadataError::Overflow(format!("{}'s message count", t.name)))?;
                }
                None => meta.topics.push(TopicInfo {
                    name: channel.topic.clone(),
                    type_name,
                    message_count: count,
                    type_description_hash: hash,
                }),
            }
        }
        let (starting_time_ns, duration_ns) = match content.times {
            Some((start, end)) if content.message_count > 0 => (start, end.saturating_sub(start)),
            _ => (EMPTY_STARTING_TIME_NS, 0),
        };
        meta.files.push(BagFile {
            path: name.clone(),
            starting_time_ns,
            duration_ns,
            message_count: content.message_count,
        });
    }
    Ok(meta)
}

/// What one MCAP file holds: each channel with its message count (by channel id), the file's
/// message count and its first and last log times.
struct FileContent {
    channels: Vec<(Arc<mcap::Channel<'static>>, u64)>,
    message_count: u64,
    times: Option<(u64, u64)>,
}

fn from_summary(path: &Path, summary: &mcap::Summary) -> Result<FileContent, BagMetadataError> {
    let Some(stats) = summary.stats.as_ref() else {
        return Err(BagMetadataError::Channel {
            path: path.into(),
            topic: String::new(),
            problem: "no statistics".into(),
        });
    };
    let mut channels: Vec<_> = summary
        .channels
        .values()
        .map(|c| (c.clone(), stats.channel_message_counts.get(&c.id).copied().unwrap_or(0)))
        .collect();
    channels.sort_by_key(|(c, _)| c.id);
    let sum = checked_sum(channels.iter().map(|(_, n)| *n), "the channels' message count")?;
    if sum != stats.message_count {
        return Err(BagMetadataError::Channel {
            path: path.into(),
            topic: String::new(),
            problem: format!(
                "the statistics count {} messages but {sum} over the channels the summary lists",
                stats.message_count
            ),
        });
    }
    Ok(FileContent {
        channels,
        message_count: stats.message_count,
        times: Some((stats.message_start_time, stats.message_end_time)),
    })
}

/// The summary section of an MCAP file, if it has one, read from the end of the file without
/// reading the rest (as `mcap::Summary::read` does on a file mapped in memory).
/// Whether the MCAP file at `path` ends in its summary (its writer finished it), read from its
/// end without reading the file whole.
pub fn has_summary(path: &Path) -> bool {
    File::open(path).ok().is_some_and(|mut f| read_summary(&mut f).ok().flatten().is_some())
}

fn read_summary(file: &mut File) -> mcap::McapResult<Option<mcap::Summary>> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    let size = file.metadata()?.len();
    let mut reader = SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(size));
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Streams the file's messages from its start: channels, counts and times as they come.
fn from_stream(path: &Path, source: impl Read) -> Result<FileContent, BagMetadataError> {
    let mut channels: Vec<(Arc<mcap::Channel<'static>>, u64)> = Vec::new();
    let mut message_count = 0u64;
    let mut times: Option<(u64, u64)> = None;
    for m in mcap::io::MessageReader::new(source) {
        let m = m.map_err(|source| BagMetadataError::Mcap {
            path: path.to_path_buf(),
            context: "reading its messages (a killed recorder's file is repaired first)",
            source,
        })?;
        message_count = message_count.saturating_add(1);
        times = Some(match times {
            None => (m.log_time, m.log_time),
            Some((a, b)) => (a.min(m.log_time), b.max(m.log_time)),
        });
        match channels.iter_mut().find(|(c, _)| c.id == m.channel.id) {
            Some((_, n)) => *n = n.saturating_add(1),
            None => channels.push((m.channel, 1)),
        }
    }
    channels.sort_by_key(|(c, _)| c.id);
    Ok(FileContent { channels, message_count, times })
}

/// A channel's type (its schema's name) and type hash, if `metadata.yaml` can describe it.
fn describe_channel(path: &Path, c: &mcap::Channel<'_>) -> Result<(String, String), BagMetadataError> {
    let problem = |problem: String| BagMetadataError::Channel { path: path.into(), topic: c.topic.clone(), problem };
    if c.message_encoding != SERIALIZATION_FORMAT {
        return Err(problem(format!("message encoding {:?}, not {SERIALIZATION_FORMAT}", c.message_encoding)));
    }
    let Some(schema) = c.schema.as_ref() else {
        return Err(problem("no schema (rosbag2 takes the topic's type from it)".into()));
    };
    let Some(qos) = c.metadata.get(CHANNEL_QOS_KEY) else {
        return Err(problem(format!("no {CHANNEL_QOS_KEY} channel metadata")));
    };
    let ours = offered_qos_node(&c.topic);
    if !parse(qos).is_ok_and(|q| q.semantic_eq(&ours)) {
        return Err(problem(format!(
            "its {CHANNEL_QOS_KEY} {qos:?} is not the profile metadata.yaml gives it (bag_metadata::offered_qos_profiles_yaml)"
        )));
    }
    let hash = c.metadata.get(CHANNEL_TYPE_HASH_KEY).cloned().unwrap_or_default();
    Ok((schema.name.clone(), hash))
}

fn checked_sum(mut values: impl Iterator<Item = u64>, what: &str) -> Result<u64, BagMetadataError> {
    values.try_fold(0u64, |a, b| a.checked_add(b)).ok_or_else(|| BagMetadataError::Overflow(what.into()))
}

/// A bag file must be a plain name in the bag directory: rosbag2 joins it to the directory, and
/// `rosbags` keeps only its last component.
fn check_file_name(name: &str) -> Result<(), BagMetadataError> {
    let plain = !name.is_empty() && name != "." && name != ".." && !name.contains(['/', '\\', '\0']);
    if plain {
        Ok(())
    } else {
        Err(BagMetadataError::BadFilePath(name.into()))
    }
}

// ---- emitting ----

/// Appends `s` as a YAML scalar: plain where it can only be read back as this string,
/// double-quoted (with escapes) otherwise.
fn push_scalar(out: &mut String, s: &str) {
    if plain_ok(s) {
        out.push_str(s);
        return;
    }
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            '\u{0}'..='\u{1f}' | '\u{7f}'..='\u{9f}' => {
                let _ = write!(out, "\\x{:02x}", c as u32);
            }
            '\u{2028}' => out.push_str("\\L"),
            '\u{2029}' => out.push_str("\\P"),
            '\u{feff}' | '\u{fffe}' | '\u{ffff}' => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
}

/// Whether `s` written plain reads back as the string `s` in every YAML schema (1.1 and 1.2):
/// letters, digits and `_./-`, starting with a letter, `_` or `/`, and not a word YAML 1.1
/// reads as a boolean or null.
fn plain_ok(s: &str) -> bool {
    let Some(first) = s.chars().next() else { return false };
    if !(first.is_ascii_alphabetic() || first == '_' || first == '/') {
        return false;
    }
    if !s.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '/' | '-')) {
        return false;
    }
    let lower = s.to_ascii_lowercase();
    !matches!(lower.as_str(), "y" | "n" | "yes" | "no" | "true" | "false" | "on" | "off" | "null")
}

// ---- parsing ----

/// A YAML node as parsed: scalars keep their text and whether they were plain (unquoted).
#[derive(Clone, Debug, PartialEq)]
enum Node {
    Scalar { value: String, plain: bool },
    Seq(Vec<Node>),
    Map(Vec<(String, Node)>),
}

/// A scalar's meaning under YAML's core schema, for comparing documents written by different
/// emitters.
#[derive(Debug, PartialEq)]
enum Resolved<'a> {
    Null,
    Bool(bool),
    Int(i128),
    Float(f64),
    Str(&'a str),
}

impl Node {
    fn resolve(&self) -> Option<Resolved<'_>> {
        let Node::Scalar { value, plain } = self else { return None };
        if !plain {
            return Some(Resolved::Str(value));
        }
        let v = value.as_str();
        Some(match v {
            "" | "~" | "null" | "Null" | "NULL" => Resolved::Null,
            "true" | "True" | "TRUE" => Resolved::Bool(true),
            "false" | "False" | "FALSE" => Resolved::Bool(false),
            _ => {
                let digits = v.strip_prefix(['-', '+']).unwrap_or(v);
                if !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) {
                    match v.parse::<i128>() {
                        Ok(i) => Resolved::Int(i),
                        Err(_) => Resolved::Str(v),
                    }
                } else if v.bytes().any(|b| b.is_ascii_digit())
                    && v.bytes().all(|b| b.is_ascii_digit() || matches!(b, b'.' | b'e' | b'E' | b'+' | b'-'))
                {
                    v.parse::<f64>().map(Resolved::Float).unwrap_or(Resolved::Str(v))
                } else {
                    Resolved::Str(v)
                }
            }
        })
    }

    fn is_null(&self) -> bool {
        self.resolve() == Some(Resolved::Null)
    }

    /// Equal as data: mappings whatever their key order, scalars by meaning.
    fn semantic_eq(&self, other: &Node) -> bool {
        match (self, other) {
            (Node::Seq(a), Node::Seq(b)) => a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.semantic_eq(y)),
            (Node::Map(a), Node::Map(b)) => {
                a.len() == b.len() && a.iter().all(|(k, v)| b.iter().any(|(l, w)| k == l && v.semantic_eq(w)))
            }
            (Node::Scalar { .. }, Node::Scalar { .. }) => self.resolve() == other.resolve(),
            _ => false,
        }
    }

    fn describe(&self) -> &'static str {
        match self {
            Node::Seq(_) => "a sequence",
            Node::Map(_) => "a mapping",
            Node::Scalar { .. } => match self.resolve() {
                Some(Resolved::Null) => "null",
                Some(Resolved::Str(_)) => "a string",
                _ => "a number or boolean",
            },
        }
    }

    /// A short text of the node for messages.
    fn brief(&self) -> String {
        let mut s = format!("{self:?}");
        if s.len() > 200 {
            let mut end = 200;
            while !s.is_char_boundary(end) {
                end = end.saturating_sub(1);
            }
            s.truncate(end);
            s.push('…');
        }
        s
    }
}

/// Parses one YAML document into a [`Node`] tree.
fn parse(text: &str) -> Result<Node, BagMetadataError> {
    let mut b = Builder::default();
    let mut parser = Parser::new_from_str(text);
    let parsed = parser.load(&mut b, true);
    if let Some(e) = b.error {
        return Err(BagMetadataError::Yaml(e));
    }
    parsed.map_err(|e| BagMetadataError::Yaml(e.to_string()))?;
    b.root.ok_or_else(|| BagMetadataError::Yaml("the text holds no YAML document".into()))
}

enum Frame {
    Seq(Vec<Node>),
    Map(Vec<(String, Node)>, Option<String>),
}

#[derive(Default)]
struct Builder {
    stack: Vec<Frame>,
    root: Option<Node>,
    error: Option<String>,
}

impl Builder {
    fn fail(&mut self, what: &str, mark: Marker) {
        if self.error.is_none() {
            self.error = Some(format!("{what} at line {}, column {}", mark.line(), mark.col().saturating_add(1)));
        }
    }

    fn push_node(&mut self, node: Node, mark: Marker) {
        match self.stack.last_mut() {
            None => {
                if self.root.is_some() {
                    self.fail("a second YAML document", mark);
                } else {
                    self.root = Some(node);
                }
            }
            Some(Frame::Seq(items)) => items.push(node),
            Some(Frame::Map(entries, pending)) => match pending.take() {
                Some(key) => entries.push((key, node)),
                None => match node {
                    Node::Scalar { value, .. } => {
                        if entries.iter().any(|(k, _)| *k == value) {
                            let what = format!("the key {value:?} twice in one mapping");
                            self.fail(&what, mark);
                        } else {
                            *pending = Some(value);
                        }
                    }
                    _ => self.fail("a mapping key that is not a scalar", mark),
                },
            },
        }
    }
}

impl MarkedEventReceiver for Builder {
    fn on_event(&mut self, ev: Event, mark: Marker) {
        if self.error.is_some() {
            return;
        }
        match ev {
            Event::Scalar(value, style, _anchor, tag) => {
                let plain = style == TScalarStyle::Plain && tag.is_none();
                self.push_node(Node::Scalar { value, plain }, mark);
            }
            Event::SequenceStart(..) | Event::MappingStart(..) => {
                if self.stack.len() >= MAX_DEPTH {
                    self.fail("nesting deeper than metadata.yaml ever is", mark);
                    return;
                }
                self.stack.push(match ev {
                    Event::SequenceStart(..) => Frame::Seq(Vec::new()),
                    _ => Frame::Map(Vec::new(), None),
                });
            }
            Event::SequenceEnd | Event::MappingEnd => match self.stack.pop() {
                Some(Frame::Seq(items)) => self.push_node(Node::Seq(items), mark),
                Some(Frame::Map(entries, None)) => self.push_node(Node::Map(entries), mark),
                Some(Frame::Map(_, Some(_))) | None => self.fail("an unbalanced collection", mark),
            },
            Event::Alias(_) => self.fail("a YAML alias (not used by metadata.yaml)", mark),
            Event::Nothing | Event::StreamStart | Event::StreamEnd | Event::DocumentStart | Event::DocumentEnd => {}
        }
    }
}

fn map_of<'a>(n: &'a Node, path: &str) -> Result<&'a [(String, Node)], BagMetadataError> {
    match n {
        Node::Map(entries) => Ok(entries),
        other => Err(BagMetadataError::Field {
            path: if path.is_empty() { "the document".into() } else { path.into() },
            problem: format!("expected a mapping, found {}", other.describe()),
        }),
    }
}

fn seq_of<'a>(n: &'a Node, path: &str) -> Result<&'a [Node], BagMetadataError> {
    match n {
        Node::Seq(items) => Ok(items),
        other => Err(BagMetadataError::Field {
            path: path.into(),
            problem: format!("expected a sequence, found {}", other.describe()),
        }),
    }
}

fn field<'a>(m: &'a [(String, Node)], key: &str, path: &str) -> Result<&'a Node, BagMetadataError> {
    m.iter().find(|(k, _)| k == key).map(|(_, v)| v).ok_or_else(|| BagMetadataError::Field {
        path: if path.is_empty() { key.into() } else { format!("{path}.{key}") },
        problem: "missing".into(),
    })
}

/// A string value: any scalar but null, as written.
fn str_of(n: &Node, path: &str) -> Result<String, BagMetadataError> {
    match n {
        Node::Scalar { value, .. } if !n.is_null() => Ok(value.clone()),
        other => Err(BagMetadataError::Field {
            path: path.into(),
            problem: format!("expected a string, found {}", other.describe()),
        }),
    }
}

/// A non-negative integer: a plain scalar of decimal digits that fits in 64 bits.
fn u64_of(n: &Node, path: &str) -> Result<u64, BagMetadataError> {
    if let Node::Scalar { value, plain: true } = n {
        if !value.is_empty() && value.bytes().all(|b| b.is_ascii_digit()) {
            if let Ok(v) = value.parse::<u64>() {
                return Ok(v);
            }
        }
    }
    let found = match n {
        Node::Scalar { value, .. } => format!("{value:?}"),
        other => other.describe().into(),
    };
    Err(BagMetadataError::Field {
        path: path.into(),
        problem: format!("expected a non-negative integer, found {found}"),
    })
}

fn nested_u64(m: &[(String, Node)], key: &str, inner: &str, path: &str) -> Result<u64, BagMetadataError> {
    let p = format!("{path}.{key}");
    let m = map_of(field(m, key, path)?, &p)?;
    u64_of(field(m, inner, &p)?, &format!("{p}.{inner}"))
}

fn expect_str(m: &[(String, Node)], key: &str, path: &str, expected: &str) -> Result<(), BagMetadataError> {
    let p = format!("{path}.{key}");
    let n = field(m, key, path)?;
    // An empty string may be written `""`, `''` or left empty (null).
    let found = if expected.is_empty() && n.is_null() { String::new() } else { str_of(n, &p)? };
    if found == expected {
        Ok(())
    } else {
        Err(BagMetadataError::Unsupported { path: p, found, expected: format!("{expected:?}") })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::process::Command;

    fn sample() -> BagMetadata {
        BagMetadata {
            files: vec![
                BagFile {
                    path: "recording.mcap".into(),
                    starting_time_ns: 0,
                    duration_ns: 1_999_000_000,
                    message_count: 7,
                },
                BagFile {
                    path: "recording.2.mcap".into(),
                    starting_time_ns: 2_500_000_000,
                    duration_ns: 500_000_000,
                    message_count: 3,
                },
            ],
            topics: vec![
                TopicInfo {
                    name: "/robot/1/state".into(),
                    type_name: "cotransport_msgs/msg/RobotState".into(),
                    message_count: 9,
                    type_description_hash: String::new(),
                },
                TopicInfo {
                    name: "/tf_static".into(),
                    type_name: "tf2_msgs/msg/TFMessage".into(),
                    message_count: 1,
                    type_description_hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
                        .into(),
                },
            ],
            custom_data: vec![("period_s".into(), "0.001".into()), ("scenario".into(), "line".into())],
        }
    }

    /// The exact text, in yaml-cpp's layout (rosbag2's own files, e.g. rosbag2_tests' resources).
    const SAMPLE_YAML: &str = r#"rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 3000000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 10
  topics_with_message_count:
    - topic_metadata:
        name: /robot/1/state
        type: cotransport_msgs/msg/RobotState
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: ""
      message_count: 9
    - topic_metadata:
        name: /tf_static
        type: tf2_msgs/msg/TFMessage
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087
      message_count: 1
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - recording.mcap
    - recording.2.mcap
  files:
    - path: recording.mcap
      starting_time:
        nanoseconds_since_epoch: 0
      duration:
        nanoseconds: 1999000000
      message_count: 7
    - path: recording.2.mcap
      starting_time:
        nanoseconds_since_epoch: 2500000000
      duration:
        nanoseconds: 500000000
      message_count: 3
  custom_data:
    period_s: "0.001"
    scenario: line
  ros_distro: jazzy"#;

    #[test]
    fn bag_metadata_writes_rosbag2s_layout_exactly() {
        assert_eq!(sample().to_yaml(), SAMPLE_YAML);
        assert_eq!(sample().starting_time_ns(), 0);
        assert_eq!(sample().duration_ns(), 3_000_000_000);
        assert_eq!(sample().message_count(), 10);
    }

    #[test]
    fn bag_metadata_round_trips() {
        let m = sample();
        assert_eq!(BagMetadata::from_yaml(&m.to_yaml()).unwrap(), m);
        let tricky = [
            "",
            " lead",
            "trail ",
            "a: b",
            "# c",
            "0.001",
            "1e3",
            "-1",
            "+2",
            ".inf",
            "true",
            "Yes",
            "off",
            "null",
            "~",
            "x\"y",
            "back\\slash",
            "line\nbreak\ttab\r",
            "\u{1}\u{7f}\u{85}\u{2028}\u{2029}\u{feff}",
            "θ ünïcode ✓",
            "[a]",
            "{b}",
            "&anchor",
            "*alias",
            "!tag",
            "%",
            "@",
            "`",
            "'single'",
            "- item",
            "? key",
            "|",
            ">",
            "a,b",
            "0x1F",
            "0o17",
            "1_000",
            "12:30",
            "2001-12-14",
            "=",
            "<<",
        ];
        let mut m = sample();
        m.custom_data = tricky.iter().enumerate().map(|(i, v)| (format!("k{i} {v}"), v.to_string())).collect();
        m.custom_data.push(("".into(), "empty key".into()));
        m.topics[0].name = "/with space/ü".into();
        m.topics[0].type_name = "pkg/msg/T: x".into();
        m.files[0].path = "odd name #1.mcap".into();
        let text = m.to_yaml();
        assert_eq!(BagMetadata::from_yaml(&text).unwrap(), m, "{text}");
    }

    #[test]
    fn bag_metadata_of_an_empty_bag() {
        let m = BagMetadata {
            files: vec![BagFile {
                path: "recording.mcap".into(),
                starting_time_ns: EMPTY_STARTING_TIME_NS,
                duration_ns: 0,
                message_count: 0,
            }],
            topics: vec![],
            custom_data: vec![],
        };
        assert_eq!(m.starting_time_ns(), 9_223_372_036_854_775_807);
        assert_eq!(m.duration_ns(), 0);
        let text = m.to_yaml();
        assert!(text.contains("  topics_with_message_count:\n    []\n"), "{text}");
        assert!(text.contains("  custom_data: ~\n"), "{text}");
        assert_eq!(BagMetadata::from_yaml(&text).unwrap(), m);
        let none = BagMetadata::default();
        assert_eq!(BagMetadata::from_yaml(&none.to_yaml()).unwrap(), none);
        // An empty file between two others changes neither the start nor the duration.
        let mut m = sample();
        m.files.insert(
            1,
            BagFile {
                path: "recording.3.mcap".into(),
                starting_time_ns: EMPTY_STARTING_TIME_NS,
                duration_ns: 0,
                message_count: 0,
            },
        );
        assert_eq!((m.starting_time_ns(), m.duration_ns()), (0, 3_000_000_000));
        assert_eq!(BagMetadata::from_yaml(&m.to_yaml()).unwrap(), m);
    }

    #[test]
    fn bag_metadata_reads_other_emitters_layouts() {
        // Flow style, other key order, single quotes, a null custom_data, ruamel's way of
        // breaking a long value onto the next line, a document start marker.
        let text = "---\nrosbag2_bagfile_information: {ros_distro: rosbags, version: 9,\n  storage_identifier: 'mcap',\n  \
            compression_format: '', compression_mode: , custom_data: null,\n  duration: {nanoseconds: 5}, starting_time: {nanoseconds_since_epoch: 10},\n  \
            message_count: 2, relative_file_paths: [a.mcap],\n  files: [{path: a.mcap, message_count: 2, duration: {nanoseconds: 5}, starting_time: {nanoseconds_since_epoch: 10}}],\n  \
            topics_with_message_count: [{message_count: 2, topic_metadata: {name: /x, type: p/msg/T, serialization_format: cdr,\n    \
            type_description_hash: \n      RIHS01_00,\n    offered_qos_profiles: [{reliability: reliable, history: unknown, depth: 0, durability: volatile,\n      \
            deadline: {sec: 9223372036, nsec: 854775807}, lifespan: {sec: 9223372036, nsec: 854775807}, liveliness: automatic,\n      \
            liveliness_lease_duration: {nsec: 854775807, sec: 9223372036}, avoid_ros_namespace_conventions: false}]}}]}\n";
        let m = BagMetadata::from_yaml(text).unwrap();
        assert_eq!(
            m,
            BagMetadata {
                files: vec![BagFile { path: "a.mcap".into(), starting_time_ns: 10, duration_ns: 5, message_count: 2 }],
                topics: vec![TopicInfo {
                    name: "/x".into(),
                    type_name: "p/msg/T".into(),
                    message_count: 2,
                    type_description_hash: "RIHS01_00".into()
                }],
                custom_data: vec![],
            }
        );
    }

    fn err(text: &str) -> String {
        match BagMetadata::from_yaml(text) {
            Ok(m) => panic!("accepted: {m:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn bag_metadata_refuses_bad_files_with_a_reason() {
        let good = SAMPLE_YAML;
        let cases: &[(&str, &str, &str)] = &[
            ("version: 9", "version: 8", "version 8"),
            ("version: 9", "version: \"9\"", "version: expected a non-negative integer"),
            ("storage_identifier: mcap", "storage_identifier: sqlite3", "storage_identifier: \"sqlite3\""),
            ("compression_mode: \"\"", "compression_mode: file", "compression_mode"),
            ("message_count: 10", "message_count: 11", "message_count (the sum of the topics'): 11 written"),
            ("message_count: 9\n", "message_count: 8\n", "the sum of the topics'): 10 written, but 9"),
            ("message_count: 7", "message_count: 6", "the sum of the files'): 10 written, but 9"),
            ("nanoseconds: 3000000000", "nanoseconds: 3000000001", "duration"),
            (
                "nanoseconds_since_epoch: 0\n  message_count",
                "nanoseconds_since_epoch: 1\n  message_count",
                "starting_time",
            ),
            ("    - recording.2.mcap\n", "", "relative_file_paths"),
            ("path: recording.mcap", "path: ../recording.mcap", "\"../recording.mcap\""),
            ("serialization_format: cdr", "serialization_format: ros1", "serialization_format: \"ros1\""),
            ("durability: transient_local", "durability: volatile", "offered_qos_profiles"),
            ("depth: 0", "depth: 10", "offered_qos_profiles"),
            ("name: /tf_static", "name: /robot/1/state", "offered_qos_profiles"),
            ("message_count: 1\n", "message_count: -1\n", "expected a non-negative integer, found \"-1\""),
            ("message_count: 1\n", "message_count: 18446744073709551616\n", "non-negative integer"),
            ("message_count: 1\n", "message_count: \"1\"\n", "non-negative integer"),
            ("message_count: 1\n", "message_count: 1.0\n", "non-negative integer"),
            ("  ros_distro: jazzy", "", "ros_distro: missing"),
            ("  ros_distro: jazzy", "  ros_distro: jazzy\n  version: 9", "twice"),
            ("type: tf2_msgs/msg/TFMessage", "type: ~", "type: expected a string, found null"),
            ("custom_data:\n", "custom_data: [\n", "not valid YAML"),
            ("scenario: line", "scenario: &a line\n    other: *a", "alias"),
            ("scenario: line", "period_s: x", "\"period_s\" twice"),
            ("rosbag2_bagfile_information:", "rosbag2_bagfile_informatio:", "rosbag2_bagfile_information: missing"),
        ];
        for (from, to, expect) in cases {
            assert!(good.contains(from), "{from}");
            let text = good.replacen(from, to, 1);
            let e = err(&text);
            assert!(e.contains(expect), "{from} -> {to}: {e}");
        }
        assert!(err("").contains("no YAML document"));
        assert!(err("[").contains("not valid YAML"));
        assert!(err("a: 1\n---\nb: 2\n").contains("second YAML document"));
        let deep = err(&"[".repeat(10_000));
        assert!(deep.contains("nesting") || deep.contains("recursion"), "{deep}");
        let block: String = (0..40).map(|i| format!("{}k{i}:\n", " ".repeat(i))).collect();
        assert!(err(&format!("{block}{}v", " ".repeat(40))).contains("nesting"));
        assert!(err("- 1").contains("the document: expected a mapping"));
        let mut two = sample();
        two.topics[1].name = two.topics[0].name.clone();
        // to_yaml gives both the first one's QoS: only the name repeats.
        let text = two.to_yaml();
        assert!(err(&text).contains("listed twice"), "{}", err(&text));
    }

    #[test]
    fn bag_metadata_never_panics_on_a_cut_or_damaged_file() {
        let text = SAMPLE_YAML;
        for end in (0..text.len()).filter(|&i| text.is_char_boundary(i)) {
            let _ = BagMetadata::from_yaml(&text[..end]);
        }
        let bytes = text.as_bytes();
        for i in 0..bytes.len() {
            for b in [b':', b'-', b'"', b' ', b'\n', b'[', b'{', b'&', b'*', b'!', b'|', b'\t', b'x', b'9'] {
                let mut v = bytes.to_vec();
                v[i] = b;
                if let Ok(t) = std::str::from_utf8(&v) {
                    let _ = BagMetadata::from_yaml(t);
                }
            }
        }
    }

    #[test]
    fn bag_metadata_writes_atomically_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        sample().write(dir.path()).unwrap();
        let names: Vec<_> = fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, [METADATA_FILE]);
        assert_eq!(fs::read_to_string(dir.path().join(METADATA_FILE)).unwrap(), SAMPLE_YAML);
        assert_eq!(BagMetadata::read(dir.path()).unwrap(), sample());
        // Over an existing file.
        let mut m = sample();
        m.custom_data.clear();
        m.write(dir.path()).unwrap();
        assert_eq!(BagMetadata::read(dir.path()).unwrap(), m);

        let mut bad = sample();
        bad.files[0].path = "sub/recording.mcap".into();
        assert!(matches!(bad.write(dir.path()), Err(BagMetadataError::BadFilePath(_))));
        let mut bad = sample();
        bad.topics.push(bad.topics[0].clone());
        assert!(matches!(bad.write(dir.path()), Err(BagMetadataError::DuplicateTopic(_))));
        let mut bad = sample();
        bad.custom_data.push(("period_s".into(), "0.002".into()));
        assert!(matches!(bad.write(dir.path()), Err(BagMetadataError::DuplicateCustomKey(_))));
        assert_eq!(BagMetadata::read(dir.path()).unwrap(), m, "a refused write leaves the file alone");

        let missing = dir.path().join("nope");
        assert!(matches!(BagMetadata::read(&missing), Err(BagMetadataError::Io { .. })));
        assert!(matches!(sample().write(&missing), Err(BagMetadataError::Io { .. })));
    }

    #[test]
    fn bag_metadata_qos_is_rosbag2s_yaml_list() {
        let q = parse(&offered_qos_profiles_yaml("/x")).unwrap();
        let Node::Seq(items) = &q else { panic!("{q:?}") };
        assert_eq!(items.len(), 1);
        assert!(!offered_qos_profiles_yaml("/x").ends_with('\n'));
        assert!(offered_qos_profiles_yaml("/tf_static").contains("durability: transient_local"));
        assert!(offered_qos_profiles_yaml("/tf").contains("durability: volatile"));
    }

    /// One MCAP file: `(topic, type, encoding, qos, hash, log times)` per channel.
    struct Chan<'a> {
        topic: &'a str,
        type_name: &'a str,
        encoding: &'a str,
        qos: Option<String>,
        hash: Option<&'a str>,
        times: &'a [u64],
    }

    fn chan<'a>(topic: &'a str, type_name: &'a str, times: &'a [u64]) -> Chan<'a> {
        Chan { topic, type_name, encoding: "cdr", qos: Some(offered_qos_profiles_yaml(topic)), hash: None, times }
    }

    fn write_mcap(path: &Path, chans: &[Chan<'_>], summary: bool) {
        let file = File::create(path).unwrap();
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .emit_summary_records(summary)
            .emit_summary_offsets(summary)
            .create(io::BufWriter::new(file))
            .unwrap();
        let mut ids = Vec::new();
        for c in chans {
            let schema = w.add_schema(c.type_name, "ros2msg", b"int32 a").unwrap();
            let mut meta = BTreeMap::new();
            if let Some(q) = &c.qos {
                meta.insert(CHANNEL_QOS_KEY.to_string(), q.clone());
            }
            if let Some(h) = c.hash {
                meta.insert(CHANNEL_TYPE_HASH_KEY.to_string(), h.to_string());
            }
            ids.push(w.add_channel(schema, c.topic, c.encoding, &meta).unwrap());
        }
        let mut all: Vec<(u64, u16)> =
            chans.iter().zip(&ids).flat_map(|(c, &id)| c.times.iter().map(move |&t| (t, id))).collect();
        all.sort();
        for (seq, (t, id)) in all.into_iter().enumerate() {
            let header =
                mcap::records::MessageHeader { channel_id: id, sequence: seq as u32, log_time: t, publish_time: t };
            w.write_to_known_channel(&header, &[0, 1, 0, 0, 7, 0, 0, 0]).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn bag_metadata_from_mcap_files_with_and_without_summary() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let hash = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087";
        let mut tf = chan("/tf", "tf2_msgs/msg/TFMessage", &[20]);
        tf.hash = Some(hash);
        let first = [
            chan("/robot/1/state", "cotransport_msgs/msg/RobotState", &[0, 1_000_000, 2_000_000]),
            tf,
            chan("/events", "cotransport_msgs/msg/Event", &[]),
        ];
        write_mcap(&d.join("recording.mcap"), &first, true);
        let second = [
            chan("/tf_static", "tf2_msgs/msg/TFMessage", &[7_000_000]),
            chan("/robot/1/state", "cotransport_msgs/msg/RobotState", &[5_000_000, 9_000_000]),
        ];
        write_mcap(&d.join("recording.2.mcap"), &second, false);
        write_mcap(&d.join("recording.3.mcap"), &[chan("/tf", "tf2_msgs/msg/TFMessage", &[])], true);
        let names = ["recording.mcap".to_string(), "recording.2.mcap".into(), "recording.3.mcap".into()];
        // The first and the third are read from their summaries, the second is streamed.
        let stats = |name: &str| read_summary(&mut File::open(d.join(name)).unwrap()).unwrap().and_then(|s| s.stats);
        assert!(stats(&names[0]).is_some() && stats(&names[2]).is_some());
        assert!(stats(&names[1]).is_none());
        let m = from_mcap_files(d, &names).unwrap();
        let topic = |name: &str, type_name: &str, n: u64, h: &str| TopicInfo {
            name: name.into(),
            type_name: type_name.into(),
            message_count: n,
            type_description_hash: h.into(),
        };
        assert_eq!(
            m.topics,
            [
                topic("/robot/1/state", "cotransport_msgs/msg/RobotState", 5, ""),
                topic("/tf", "tf2_msgs/msg/TFMessage", 1, hash),
                topic("/events", "cotransport_msgs/msg/Event", 0, ""),
                topic("/tf_static", "tf2_msgs/msg/TFMessage", 1, ""),
            ]
        );
        assert_eq!(
            m.files,
            [
                BagFile { path: names[0].clone(), starting_time_ns: 0, duration_ns: 2_000_000, message_count: 4 },
                BagFile {
                    path: names[1].clone(),
                    starting_time_ns: 5_000_000,
                    duration_ns: 4_000_000,
                    message_count: 3
                },
                BagFile {
                    path: names[2].clone(),
                    starting_time_ns: EMPTY_STARTING_TIME_NS,
                    duration_ns: 0,
                    message_count: 0
                },
            ]
        );
        assert!(m.custom_data.is_empty());
        assert_eq!((m.starting_time_ns(), m.duration_ns(), m.message_count()), (0, 9_000_000, 7));
        m.write(d).unwrap();
        assert_eq!(BagMetadata::read(d).unwrap(), m);
    }

    #[test]
    fn bag_metadata_from_mcap_files_refuses_what_it_cannot_describe() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let one = |name: &str, c: Chan<'_>| {
            write_mcap(&d.join(name), &[c], true);
            from_mcap_files(d, &[name.to_string()]).map(|_| ()).unwrap_err().to_string()
        };
        let mut json = chan("/a", "p/msg/A", &[1]);
        json.encoding = "json";
        assert!(one("json.mcap", json).contains("message encoding \"json\""));
        let mut no_qos = chan("/a", "p/msg/A", &[1]);
        no_qos.qos = None;
        assert!(one("noqos.mcap", no_qos).contains("no offered_qos_profiles"));
        let mut keep_last = chan("/a", "p/msg/A", &[1]);
        keep_last.qos = Some(
            offered_qos_profiles_yaml("/a").replace("history: unknown\n  depth: 0", "history: keep_last\n  depth: 10"),
        );
        assert!(one("keeplast.mcap", keep_last).contains("is not the profile"));
        let mut latched = chan("/tf_static", "tf2_msgs/msg/TFMessage", &[1]);
        latched.qos = Some(offered_qos_profiles_yaml("/tf"));
        assert!(one("latched.mcap", latched).contains("is not the profile"));

        write_mcap(&d.join("a.mcap"), &[chan("/a", "p/msg/A", &[1])], true);
        write_mcap(&d.join("b.mcap"), &[chan("/a", "p/msg/B", &[2])], true);
        let e = from_mcap_files(d, &["a.mcap".into(), "b.mcap".into()]).unwrap_err().to_string();
        assert!(e.contains("type p/msg/B here, p/msg/A"), "{e}");
        let mut h1 = chan("/h", "p/msg/A", &[1]);
        h1.hash = Some("RIHS01_aa");
        let mut h2 = chan("/h", "p/msg/A", &[2]);
        h2.hash = Some("RIHS01_bb");
        write_mcap(&d.join("h1.mcap"), &[h1], true);
        write_mcap(&d.join("h2.mcap"), &[h2], true);
        let e = from_mcap_files(d, &["h1.mcap".into(), "h2.mcap".into()]).unwrap_err().to_string();
        assert!(e.contains("type hash RIHS01_bb here"), "{e}");

        // A killed recorder's file: cut inside its data, summary and footer gone.
        let bytes = fs::read(d.join("a.mcap")).unwrap();
        for cut in [8, 40, bytes.len() / 2, bytes.len() - 9] {
            fs::write(d.join("cut.mcap"), &bytes[..cut]).unwrap();
            let e = from_mcap_files(d, &["cut.mcap".into()]).unwrap_err();
            assert!(matches!(e, BagMetadataError::Mcap { .. }), "{cut}: {e}");
        }
        fs::write(d.join("junk.mcap"), b"not an mcap file at all").unwrap();
        assert!(matches!(from_mcap_files(d, &["junk.mcap".into()]), Err(BagMetadataError::Mcap { .. })));
        assert!(matches!(from_mcap_files(d, &["missing.mcap".into()]), Err(BagMetadataError::Io { .. })));
        assert!(matches!(from_mcap_files(d, &["../a.mcap".into()]), Err(BagMetadataError::BadFilePath(_))));
    }

    // ---- against the Python `rosbags` writer and reader ----

    const NEEDS_PYTHON: &str = "this test needs python3 with rosbags (and ruamel.yaml, mcap): \
        ./scripts/test installs them (tests/python/requirements.txt), or run \
        `python3 -m pip install -r tests/python/requirements.txt`";

    fn python(script: &str, args: &[&Path]) -> String {
        let out = match Command::new("python3").arg("-c").arg(script).args(args).output() {
            Ok(out) => out,
            Err(e) => panic!("cannot run python3 ({e}); {NEEDS_PYTHON}"),
        };
        let stderr = String::from_utf8_lossy(&out.stderr);
        if stderr.contains("ModuleNotFoundError") {
            panic!("{stderr}\n{NEEDS_PYTHON}");
        }
        assert!(out.status.success(), "python failed:\n{stderr}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Writes bags with rosbags' rosbag2 writer (version 9, MCAP): `argv[1]` a whole bag, and
    /// two more whose MCAP files become the parts of one bag in `argv[2]`.
    const ROSBAGS_WRITE: &str = r#"
import sys, shutil
from pathlib import Path
from rosbags.rosbag2 import Writer, StoragePlugin
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from rosbags.interfaces import Qos, QosHistory, QosReliability, QosDurability, QosLiveliness, QosTime

ts = get_typestore(Stores.ROS2_JAZZY)
ts.register(get_types_from_msg("uint32 robot\nfloat64[3] pose\nstring text", "cotransport_msgs/msg/RobotState"))
inf = QosTime(9223372036, 854775807)
def qos(topic):
    d = QosDurability.TRANSIENT_LOCAL if topic == '/tf_static' else QosDurability.VOLATILE
    return [Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, d, inf, inf, QosLiveliness.AUTOMATIC, inf, False)]
State = ts.types['cotransport_msgs/msg/RobotState']
import numpy as np

def bag(path, times, custom):
    w = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
    for k, v in custom:
        w.set_custom_data(k, v)
    w.open()
    conns = {}
    for topic, typ in [('/robot/1/state', 'cotransport_msgs/msg/RobotState'), ('/tf', 'tf2_msgs/msg/TFMessage'),
                       ('/tf_static', 'tf2_msgs/msg/TFMessage'), ('/events', 'std_msgs/msg/String')]:
        conns[topic] = w.add_connection(topic, typ, typestore=ts, offered_qos_profiles=qos(topic))
    tf = ts.types['tf2_msgs/msg/TFMessage'](transforms=[])
    for t in times:
        w.write(conns['/robot/1/state'], t, ts.serialize_cdr(State(robot=1, pose=np.array([1.0, 2.0, t]), text='a'), State.__msgtype__))
        if t % 2000000 == 0:
            w.write(conns['/tf'], t, ts.serialize_cdr(tf, 'tf2_msgs/msg/TFMessage'))
    w.write(conns['/tf_static'], times[0], ts.serialize_cdr(tf, 'tf2_msgs/msg/TFMessage'))
    w.close()
    return Path(path) / (Path(path).name + '.mcap')

bag(sys.argv[1], [1000000 * k for k in range(5)],
    [('period_s', '0.001'), ('scenario', 'line: two "robots"'), ('robots', '2'), ('empty', '')])
run = Path(sys.argv[2])
run.mkdir()
part1 = bag(str(run) + '-a', [1000000 * k for k in range(4)], [])
part2 = bag(str(run) + '-b', [1000000 * k for k in range(10, 13)], [])
shutil.copy(part1, run / 'recording.mcap')
shutil.copy(part2, run / 'recording.2.mcap')
"#;

    /// Compares two metadata.yaml files with ruamel.yaml (rosbags' own YAML library): equal
    /// as data but for the keys named after them.
    const RUAMEL_COMPARE: &str = r#"
import sys
from ruamel.yaml import YAML
a = YAML(typ='safe').load(open(sys.argv[1]))['rosbag2_bagfile_information']
b = YAML(typ='safe').load(open(sys.argv[2]))['rosbag2_bagfile_information']
for k in sys.argv[3:]:
    a.pop(k, None); b.pop(k, None)
def diff(x, y, path):
    if isinstance(x, dict) and isinstance(y, dict):
        for k in sorted(set(x) | set(y)):
            if k not in x or k not in y:
                print(f'{path}.{k}: only in one'); continue
            diff(x[k], y[k], f'{path}.{k}')
    elif isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
        for i, (p, q) in enumerate(zip(x, y)):
            diff(p, q, f'{path}[{i}]')
    elif x != y or type(x) != type(y):
        print(f'{path}: {x!r} != {y!r}')
diff(a, b, '')
print('compared')
"#;

    /// Reads a bag with rosbags' AnyReader (types from the bag only) and prints each topic's
    /// decoded message count.
    const ROSBAGS_READ: &str = r#"
import sys, json
from pathlib import Path
from rosbags.highlevel import AnyReader
counts = {}
with AnyReader([Path(sys.argv[1])]) as r:
    for c, t, raw in r.messages():
        r.deserialize(raw, c.msgtype)
        counts[c.topic] = counts.get(c.topic, 0) + 1
print(json.dumps(counts, sort_keys=True))
"#;

    /// Key-by-key differences of two parsed documents, as paths.
    fn differences(a: &Node, b: &Node, path: &str, out: &mut Vec<String>) {
        match (a, b) {
            (Node::Map(x), Node::Map(y)) => {
                for (k, v) in x {
                    match y.iter().find(|(l, _)| l == k) {
                        Some((_, w)) => differences(v, w, &format!("{path}.{k}"), out),
                        None => out.push(format!("{path}.{k}: only in ours")),
                    }
                }
                for (k, _) in y.iter().filter(|(k, _)| !x.iter().any(|(l, _)| l == k)) {
                    out.push(format!("{path}.{k}: only in rosbags'"));
                }
            }
            (Node::Seq(x), Node::Seq(y)) if x.len() == y.len() => {
                for (i, (v, w)) in x.iter().zip(y).enumerate() {
                    differences(v, w, &format!("{path}[{i}]"), out);
                }
            }
            _ if a.semantic_eq(b) => {}
            _ => out.push(format!("{path}: ours {} != rosbags' {}", a.brief(), b.brief())),
        }
    }

    #[test]
    fn bag_metadata_matches_rosbags_writer_and_reader() {
        let dir = tempfile::tempdir().unwrap();
        let single = dir.path().join("single");
        let run = dir.path().join("run");
        python(ROSBAGS_WRITE, &[&single, &run]);

        // rosbags' file reads, and ours of the same content is the same data key by key, but
        // for ros_distro (rosbags writes "rosbags", we write "jazzy").
        let theirs_text = fs::read_to_string(single.join(METADATA_FILE)).unwrap();
        let theirs = BagMetadata::from_yaml(&theirs_text).unwrap();
        assert_eq!(theirs.files.len(), 1);
        assert_eq!(theirs.files[0].path, "single.mcap");
        assert_eq!(theirs.message_count(), 5 + 3 + 1);
        assert_eq!(
            theirs.custom_data,
            // ruamel (rosbags' YAML library) sorts the keys.
            [
                ("empty".to_string(), "".to_string()),
                ("period_s".into(), "0.001".into()),
                ("robots".into(), "2".into()),
                ("scenario".into(), "line: two \"robots\"".into()),
            ]
        );
        assert!(theirs.topics.iter().all(|t| t.type_description_hash.starts_with("RIHS01_")));
        let ours_text = theirs.to_yaml();
        let (ours_node, theirs_node) = (parse(&ours_text).unwrap(), parse(&theirs_text).unwrap());
        let mut diffs = Vec::new();
        differences(&ours_node, &theirs_node, "", &mut diffs);
        assert_eq!(
            diffs,
            [".rosbag2_bagfile_information.ros_distro: ours Scalar { value: \"jazzy\", plain: true } \
              != rosbags' Scalar { value: \"rosbags\", plain: true }"],
            "{ours_text}\n---\n{theirs_text}"
        );
        // The same with ruamel.yaml, rosbags' YAML library, as the judge.
        let ours_path = dir.path().join("ours.yaml");
        fs::write(&ours_path, &ours_text).unwrap();
        let out = python(RUAMEL_COMPARE, &[&ours_path, &single.join(METADATA_FILE), Path::new("ros_distro")]);
        assert_eq!(out, "compared\n", "ruamel finds differences:\n{out}");

        // The metadata rebuilt from rosbags' MCAP file alone is the same but for what an MCAP
        // file does not hold: custom data, and the type hashes (rosbags' channels carry none).
        let rebuilt = from_mcap_files(&single, &["single.mcap".into()]).unwrap();
        let mut expected = theirs.clone();
        expected.custom_data.clear();
        expected.topics.iter_mut().for_each(|t| t.type_description_hash.clear());
        assert_eq!(rebuilt, expected);

        // Two parts of one bag: metadata from the files, written by us, read by rosbags as one
        // bag (every message of both files, decoded with the bag's own definitions).
        let parts = ["recording.mcap".to_string(), "recording.2.mcap".into()];
        let mut m = from_mcap_files(&run, &parts).unwrap();
        m.custom_data.push(("period_s".into(), "0.001".into()));
        m.write(&run).unwrap();
        assert_eq!(m.files.iter().map(|f| f.message_count).collect::<Vec<_>>(), [4 + 2 + 1, 3 + 2 + 1]);
        assert_eq!((m.starting_time_ns(), m.duration_ns()), (0, 12_000_000));
        let counts = python(ROSBAGS_READ, &[&run]);
        assert_eq!(counts.trim(), r#"{"/robot/1/state": 7, "/tf": 4, "/tf_static": 2}"#);
    }
}
