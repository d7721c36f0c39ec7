//! The recording: a ROS 2 (Jazzy) bag, written tick by tick (docs/RECORDING.md).
//!
//! A run directory is a rosbag2 bag directory: `metadata.yaml` ([`crate::bag_metadata`]) beside
//! the bag's MCAP files — `recording.mcap`, then `recording.2.mcap`, … from restarted recorders
//! (parts of one bag, as rosbag2 splits one). Each file has rosbag2's `ros2` profile, `ros2msg`
//! schemas with their full definitions ([`crate::ros2::definition`]) and CDR messages; chunks
//! are indexed and checksummed but not compressed ([`COMPRESSION`]), and the file ends with a
//! summary, so readers can seek.
//!
//! Topics (`i` = 1..=robots):
//! - every tick: `/robot/<i>/state` (`cotransport_msgs/msg/RobotState`), `/robot/<i>/command`
//!   (`cotransport_msgs/msg/RobotCommand`), `/plant/telemetry`
//!   (`cotransport_msgs/msg/PlantTelemetry`); `/events` (`cotransport_msgs/msg/Event`) as they
//!   happen;
//! - for tools that draw, every [`VISUAL_PERIOD_S`] of simulated time (50 Hz): `/tf`
//!   (`world` → `load`, `world` → `load_desired`), `/load/pose` and `/load/desired`
//!   (`geometry_msgs/msg/PoseStamped`), `/robot/<i>/wrench` (`geometry_msgs/msg/WrenchStamped`,
//!   the measured contact force in the grasp frame `grasp_<i>`), `/scene`
//!   (`visualization_msgs/msg/MarkerArray`); once per file, `/tf_static` (`load` → `grasp_<i>`;
//!   without ground truth none: `/tf` then carries `world` → `grasp_<i>` at each robot's reading).
//!
//! Times: a message's log time and header stamp are its *simulated* time in nanoseconds
//! (`t_k = k T`; for a command, the start of the step it acts on, `t_{k+1}`); its publish time is
//! its `CLOCK_MONOTONIC` stamp, or the log time where it has none (the simulator).
//!
//! The writer encodes into one reused buffer and allocates nothing per message (the `mcap`
//! writer's per-chunk indexes still grow now and then); a [`Tap`] sees every message it
//! writes, for a live view.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use cotransport_core::{PlantTelemetry, RobotCommand, RobotSample, LAW_STATE_LEN, MAX_RT_ROBOTS};
use cotransport_plant::observe::{Observer, TickView};
use cotransport_scenario::Scenario;
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, McapError, WriteOptions};

use crate::ros2::{
    self, Cdr, ColorRgba, EventMsg, Header, Marker, PlantTelemetryMsg, Point, Pose, PoseStamped, RobotCommandMsg,
    RobotState, RobotTruth, Seq, Transform, TransformStamped, Vector3, Wrench, WrenchStamped,
};

/// Name of the MCAP Metadata record that describes the run (scenario, domain, mode, its TOML).
pub const METADATA_NAME: &str = "cotransport";
/// Name of the MCAP Metadata record each file ends with: `ground_truth` is `"false"` when the
/// plant had none (hardware: the load's pose and the true forces are NaN, and `/load/pose` and
/// the `load` frame are absent), `"true"` otherwise. `metadata.yaml`'s `custom_data` says it too.
pub const METADATA_GROUND_TRUTH: &str = "cotransport.plant";
/// rosbag2's MCAP profile.
pub const PROFILE: &str = "ros2";
/// `message_encoding` of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// `encoding` of every schema.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Topic of the plant's telemetry.
pub const TELEMETRY_TOPIC: &str = "/plant/telemetry";
/// Topic of the run's events.
pub const EVENTS_TOPIC: &str = "/events";
/// Topic of the moving frames.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the frames that never move.
pub const TF_STATIC_TOPIC: &str = "/tf_static";
/// Topic of the 3D scene.
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the load's pose.
pub const LOAD_POSE_TOPIC: &str = "/load/pose";
/// Topic of the desired load pose.
pub const LOAD_DESIRED_TOPIC: &str = "/load/desired";
/// The fixed frame.
pub const WORLD_FRAME: &str = "world";
/// The load's frame (its centre, rotated with it).
pub const LOAD_FRAME: &str = "load";
/// The desired load pose's frame.
pub const LOAD_DESIRED_FRAME: &str = "load_desired";
/// Simulated time between two messages of the topics tools draw (`/tf`, `/scene`, the poses,
/// the wrenches): 20 ms, 50 Hz. A picture needs no more, and at 128 robots every tick would
/// cost more than the rest of the recording.
pub const VISUAL_PERIOD_S: f64 = 0.02;
/// Length of a force arrow in `/scene` per newton [m/N].
pub const FORCE_ARROW_M_PER_N: f64 = 0.01;
/// Most robots one file can carry (three channels each; MCAP channel ids are 16-bit).
pub const MAX_ROBOTS: usize = 20_000;
/// Points of the desired path's line strip in `/scene`.
const PATH_POINTS: usize = 200;

/// Chunk compression: none, rosbag2's own default for MCAP. The recorder shares two cores with
/// the real-time loops and gets what they leave (at 128 robots a tenth of a core); LZ4 and its
/// frame checksum were half of its time per tick (docs/BENCHMARKS.md, "The recorder"). CDR of
/// measured floats compresses little (about 2× with LZ4); a finished file can be compressed
/// afterwards by any MCAP writer, and readers take either.
pub const COMPRESSION: Option<Compression> = None;

/// Target uncompressed chunk size: about 15 ms of a 64-robot, 1 kHz run. Foxglove loads a time
/// range chunk by chunk, and larger chunks barely compress better but make the writer stall
/// longer when one is closed (docs/BENCHMARKS.md, "Measured reasons in the code").
const CHUNK_SIZE: u64 = 1 << 20;
/// The size a recorder's bag file grows to before it goes on in the next [MiB]
/// (`--bag-split`, [`BagWriter::split_files`]). The MCAP writer keeps one index entry per
/// chunk for the file's summary — about 0.9 kB a chunk at 3 robots: an hour unsplit grew the
/// recorder by 7.4 MB (docs/BENCHMARKS.md, "An hour under load") — so 256 chunks a file bound
/// it to a few hundred kB; 256 MiB is about 1.8 minutes of 3 robots at 1 kHz, 5 s of 64.
pub const SPLIT_MIB_DEFAULT: u64 = 256;
/// Output buffer between the MCAP writer and the file.
const FILE_BUFFER: usize = 1 << 20;

/// Topic of robot `robot`'s samples (1-based).
pub fn state_topic(robot: usize) -> String {
    format!("/robot/{robot}/state")
}

/// Topic of robot `robot`'s commands (1-based).
pub fn command_topic(robot: usize) -> String {
    format!("/robot/{robot}/command")
}

/// Topic of robot `robot`'s measured wrench (1-based).
pub fn wrench_topic(robot: usize) -> String {
    format!("/robot/{robot}/wrench")
}

/// The grasp frame of robot `robot` (1-based): at its attachment point, oriented as the load.
pub fn grasp_frame(robot: usize) -> String {
    format!("grasp_{robot}")
}

/// What can go wrong writing or reading a recording. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// The file could not be created or read.
    #[error("cannot open recording {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// The MCAP writer or reader failed while `context` (an I/O error is wrapped in here too).
    #[error("recording {path}: {context}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What was being done, e.g. "writing /robot/3/state" or "writing the summary".
        context: String,
        /// The writer's error.
        source: McapError,
    },
    /// Flushing or syncing the finished file failed.
    #[error("recording {path}: flushing to disk: {source}")]
    Flush {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// A message could not be encoded (a sequence longer than CDR's 32-bit length).
    #[error("recording {path}: encoding a message on {topic}: {source}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// Its channel.
        topic: String,
        /// The encoder's error.
        source: cdr_encoding::Error,
    },
    /// A message read back is not what its channel says.
    #[error("recording {path}: a message on {topic} is not a {what}: {source}")]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// Its channel.
        topic: String,
        /// What it should be.
        what: &'static str,
        /// Why it is not.
        source: ros2::DecodeError,
    },
    /// The file is an MCAP file but not a ROS 2 bag of this project (e.g. the JSON recording
    /// of cotransport before the bag).
    #[error(
        "recording {path} is not a ROS 2 bag ({found}): this version reads ROS 2 bags (profile ros2, CDR messages); \
         a recording of the earlier JSON format can be read with the cotransport that wrote it, or run the scenario again"
    )]
    NotABag {
        /// The file.
        path: PathBuf,
        /// What it is instead.
        found: String,
    },
    /// A sample or command named a robot the file has no channel for.
    #[error("recording {path}: robot {robot} has no {kind} channel (the recording has robots 1..={robots})")]
    UnknownRobot {
        /// The file.
        path: PathBuf,
        /// "state" or "command".
        kind: &'static str,
        /// The robot the message named.
        robot: u32,
        /// Robots in the file.
        robots: usize,
    },
    /// A telemetry message's robots are not the run's (the bag is another run's, or its
    /// scenario was changed).
    #[error("recording {path}: the telemetry of tick {tick} has {found} robots, the run has {robots}")]
    TelemetryRobots {
        /// The file.
        path: PathBuf,
        /// The tick.
        tick: u64,
        /// Robots in the message.
        found: usize,
        /// Robots in the run.
        robots: usize,
    },
    /// More robots than the file or the message can hold.
    #[error("recording {path}: {what} has {robots} robots, at most {max} are supported")]
    TooManyRobots {
        /// The file.
        path: PathBuf,
        /// "the recording" or "telemetry".
        what: &'static str,
        /// Robots asked for.
        robots: usize,
        /// The limit.
        max: usize,
    },
    /// The bag's `metadata.yaml` could not be written or read.
    #[error(transparent)]
    Metadata(#[from] crate::bag_metadata::BagMetadataError),
}

/// Sees every message the writer writes (a live view): `wanted` is asked first, so a message
/// nobody wants costs nothing more; `offer` must never block.
pub trait Tap {
    /// Whether anyone wants channel `channel`'s messages now.
    fn wanted(&self, channel: usize) -> bool;
    /// One message of channel `channel` (CDR, encapsulation header included) at `log_time_ns`.
    fn offer(&self, channel: usize, log_time_ns: u64, data: &[u8]);
}

/// One channel of a recording, as a live view advertises it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The topic.
    pub topic: String,
    /// Its type, `pkg/msg/Type`.
    pub type_name: &'static str,
    /// The type's full `ros2msg` definition.
    pub definition: String,
    /// A message every tick (`state`, `command`, `telemetry`), not one of the drawn topics or
    /// the events.
    pub every_tick: bool,
}

/// A channel being written: its MCAP id, next sequence number and messages so far.
#[derive(Clone, Debug)]
struct Channel {
    id: u16,
    sequence: u32,
    topic: String,
    type_name: &'static str,
    every_tick: bool,
}

/// The channels of a file, by what they carry (indexes into [`BagWriter::channels`]).
#[derive(Clone, Copy, Debug)]
struct Layout {
    robots: usize,
}

impl Layout {
    fn state(self, i: usize) -> usize {
        i
    }
    fn command(self, i: usize) -> usize {
        self.robots + i
    }
    fn wrench(self, i: usize) -> usize {
        2 * self.robots + i
    }
    fn fixed(self, k: usize) -> usize {
        3 * self.robots + k
    }
    fn telemetry(self) -> usize {
        self.fixed(0)
    }
    fn events(self) -> usize {
        self.fixed(1)
    }
    fn tf(self) -> usize {
        self.fixed(2)
    }
    fn tf_static(self) -> usize {
        self.fixed(3)
    }
    fn scene(self) -> usize {
        self.fixed(4)
    }
    fn load_pose(self) -> usize {
        self.fixed(5)
    }
    fn load_desired(self) -> usize {
        self.fixed(6)
    }
}

/// The topics of a recording of `robots` robots, in channel order ([`Layout`]), with their
/// types and whether they carry a message every tick.
fn topics(robots: usize) -> Vec<(String, &'static str, bool)> {
    let mut t = Vec::with_capacity(3 * robots + 7);
    t.extend((1..=robots).map(|i| (state_topic(i), ros2::ROBOT_STATE, true)));
    t.extend((1..=robots).map(|i| (command_topic(i), ros2::ROBOT_COMMAND, true)));
    t.extend((1..=robots).map(|i| (wrench_topic(i), ros2::WRENCH_STAMPED, false)));
    t.push((TELEMETRY_TOPIC.into(), ros2::PLANT_TELEMETRY, true));
    t.push((EVENTS_TOPIC.into(), ros2::EVENT, false));
    t.push((TF_TOPIC.into(), ros2::TF_MESSAGE, false));
    t.push((TF_STATIC_TOPIC.into(), ros2::TF_MESSAGE, false));
    t.push((SCENE_TOPIC.into(), ros2::MARKER_ARRAY, false));
    t.push((LOAD_POSE_TOPIC.into(), ros2::POSE_STAMPED, false));
    t.push((LOAD_DESIRED_TOPIC.into(), ros2::POSE_STAMPED, false));
    t
}

/// The geometry `/scene` and `/tf_static` draw, fixed for the run.
#[derive(Clone, Debug)]
struct SceneGeometry {
    /// Each robot's grasp point in the load frame (`−r_i`) [m].
    grasps: Vec<Point>,
    /// The load's outline in its frame: the grasp points around their centroid, closed.
    outline: Vec<Point>,
    /// The desired load path over the run, in the world frame.
    path: Vec<Point>,
    /// `grasp_<i>` frame names.
    grasp_frames: Vec<String>,
}

impl SceneGeometry {
    fn new(s: &Scenario) -> Self {
        let grasps: Vec<Point> =
            s.robots.iter().map(|r| Point { x: -r.body.attach_m.x, y: -r.body.attach_m.y, z: 0.0 }).collect();
        let n = grasps.len().max(1) as f64;
        let (cx, cy) = grasps.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x / n, y + p.y / n));
        let mut outline = grasps.clone();
        outline.sort_by(|a, b| (a.y - cy).atan2(a.x - cx).total_cmp(&(b.y - cy).atan2(b.x - cx)));
        if let Some(&first) = outline.first() {
            outline.push(first);
        }
        let path = (0..PATH_POINTS)
            .map(|j| {
                let p = s.trajectory.pose(s.duration_s * j as f64 / (PATH_POINTS - 1) as f64);
                Point { x: p[1], y: p[2], z: 0.0 }
            })
            .collect();
        let grasp_frames = (1..=grasps.len()).map(grasp_frame).collect();
        Self { grasps, outline, path, grasp_frames }
    }
}

/// A recording file being written: see the [module documentation](self) for its layout.
///
/// Call [`BagWriter::finish`] at the end: it writes the summary and reports the errors; dropping
/// the writer instead still completes the file, but silently.
pub struct BagWriter {
    sink: Sink,
    layout: Layout,
    geometry: SceneGeometry,
    trajectory: cotransport_controllers::trajectory::Trajectory,
    period_s: f64,
    visual_every: u64,
    static_written: bool,
    /// Every load pose drawn was known ([`METADATA_GROUND_TRUTH`]).
    ground_truth: bool,
    /// The [`METADATA_NAME`] record, which every file of a split recording repeats.
    metadata: Metadata,
    split: Option<Split>,
}

/// How a recording is split into files ([`BagWriter::split_files`]).
struct Split {
    max_file_bytes: u64,
    dir: PathBuf,
    instance: u32,
    /// The next file's split number ([`part_name`]).
    next: u32,
    /// The files finished so far, to be synced at the end.
    closed: Vec<(PathBuf, File)>,
}

/// Opens a recording file at `path` for `robots` robots: its header, schemas, channels (in
/// [`topics`] order) and `metadata`.
fn open_file(
    path: &Path,
    robots: usize,
    metadata: &Metadata,
) -> Result<(mcap::Writer<BufWriter<File>>, Vec<Channel>), BagError> {
    let file = File::create(path).map_err(|source| BagError::Io { path: path.into(), source })?;
    let mcap_err = |context: &str| {
        let context = context.to_owned();
        move |source| BagError::Mcap { path: path.into(), context, source }
    };
    let options = WriteOptions::new()
        .profile(PROFILE)
        .compression(COMPRESSION)
        // The mcap writer updates a chunk's CRC on each field of each message record (a
        // tenth of the writer's instructions at 128 robots); the data section's CRC, over
        // whole chunks, still covers every byte.
        .calculate_chunk_crcs(false)
        .chunk_size(Some(CHUNK_SIZE))
        .library(format!("cotransport/{} ({})", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER));
    let mut writer =
        options.create(BufWriter::with_capacity(FILE_BUFFER, file)).map_err(mcap_err("writing the header"))?;
    let mut schemas: BTreeMap<&'static str, u16> = BTreeMap::new();
    let mut channels = Vec::new();
    for (topic, type_name, every_tick) in topics(robots) {
        let schema = match schemas.get(type_name) {
            Some(&id) => id,
            None => {
                let text = ros2::definition(type_name).expect("every recorded type has its .msg files");
                let id = writer
                    .add_schema(type_name, SCHEMA_ENCODING, text.as_bytes())
                    .map_err(mcap_err("adding the schemas"))?;
                schemas.insert(type_name, id);
                id
            }
        };
        let meta = BTreeMap::from([
            (crate::bag_metadata::CHANNEL_QOS_KEY.to_string(), crate::bag_metadata::offered_qos_profiles_yaml(&topic)),
            (
                crate::bag_metadata::CHANNEL_TYPE_HASH_KEY.to_string(),
                ros2::type_hash(type_name).expect("every recorded type has its .msg files"),
            ),
        ]);
        let id = writer
            .add_channel(schema, &topic, MESSAGE_ENCODING, &meta)
            .map_err(mcap_err(&format!("adding channel {topic}")))?;
        channels.push(Channel { id, sequence: 0, topic, type_name, every_tick });
    }
    writer.write_metadata(metadata).map_err(mcap_err("writing the metadata"))?;
    Ok((writer, channels))
}

/// Ends a recording file: the [`METADATA_GROUND_TRUTH`] record, the last chunk, the summary
/// section and the footer, flushed to the file (not synced), which it returns.
fn close_file(mut writer: mcap::Writer<BufWriter<File>>, path: &Path, ground_truth: bool) -> Result<File, BagError> {
    let truth = Metadata {
        name: METADATA_GROUND_TRUTH.into(),
        metadata: [("ground_truth".to_string(), ground_truth.to_string())].into(),
    };
    writer.write_metadata(&truth).map_err(|source| BagError::Mcap {
        path: path.into(),
        context: "writing the plant's metadata".into(),
        source,
    })?;
    writer.finish().map_err(|source| BagError::Mcap {
        path: path.into(),
        context: "writing the summary".into(),
        source,
    })?;
    writer.into_inner().into_inner().map_err(|e| BagError::Flush { path: path.into(), source: e.into_error() })
}

impl BagWriter {
    /// Creates the file at `path` (truncating it) for `scenario`'s robots, with its schemas
    /// and channels (the [module documentation](self)); `metadata` (scenario name, domain,
    /// mode, the scenario's TOML text, …) becomes one MCAP Metadata record named
    /// [`METADATA_NAME`] (a key given twice keeps its last value).
    pub fn create(path: &Path, scenario: &Scenario, metadata: &[(&str, &str)]) -> Result<Self, BagError> {
        let robots = scenario.robots.len();
        if robots > MAX_ROBOTS {
            return Err(BagError::TooManyRobots { path: path.into(), what: "the recording", robots, max: MAX_ROBOTS });
        }
        let metadata = Metadata {
            name: METADATA_NAME.into(),
            metadata: metadata.iter().map(|&(k, v)| (k.to_owned(), v.to_owned())).collect(),
        };
        let (writer, channels) = open_file(path, robots, &metadata)?;
        let period_s = scenario.period_s;
        Ok(Self {
            sink: Sink {
                writer,
                path: path.into(),
                channels,
                messages: 0,
                bytes: 0,
                cdr: Cdr::with_capacity(64 << 10),
                tap: None,
            },
            layout: Layout { robots },
            geometry: SceneGeometry::new(scenario),
            trajectory: scenario.trajectory,
            period_s,
            visual_every: ((VISUAL_PERIOD_S / period_s).round() as u64).max(1),
            static_written: false,
            ground_truth: true,
            metadata,
            split: None,
        })
    }

    /// Splits the recording into files of about `max_file_bytes` each (none smaller than one
    /// chunk): once the file being written holds that much, [`BagWriter::roll_if_full`] closes
    /// it and goes on in the next file of recorder instance `instance` in the same directory
    /// ([`part_name`]), with the same schemas, channels and metadata, sequence numbers going on.
    /// A file's summary holds an index entry per chunk, which the MCAP writer keeps in memory
    /// until the file ends: bounded files bound it (docs/RECORDING.md, "Split files").
    pub fn split_files(&mut self, max_file_bytes: u64, instance: u32) {
        let dir = self.sink.path.parent().map(Path::to_path_buf).unwrap_or_default();
        self.split = Some(Split { max_file_bytes, dir, instance, next: 2, closed: Vec::new() });
    }

    /// Between two batches of messages: if the file is split ([`BagWriter::split_files`]) and
    /// holds its size, finishes it (its summary, flushed; synced at [`BagWriter::finish`]) and
    /// opens the next. Says whether it did.
    pub fn roll_if_full(&mut self) -> Result<bool, BagError> {
        let Some(split) = self.split.as_mut().filter(|s| self.sink.bytes >= s.max_file_bytes) else {
            return Ok(false);
        };
        let next = split.dir.join(part_name(split.instance, split.next));
        let (writer, channels) = open_file(&next, self.layout.robots, &self.metadata)?;
        // The same topics in the same order: the MCAP writer numbers them the same.
        debug_assert!(channels.iter().zip(&self.sink.channels).all(|(a, b)| a.id == b.id && a.topic == b.topic));
        split.next += 1;
        let old = std::mem::replace(&mut self.sink.writer, writer);
        let old_path = std::mem::replace(&mut self.sink.path, next);
        self.sink.bytes = 0;
        self.static_written = false;
        let file = close_file(old, &old_path, self.ground_truth)?;
        split.closed.push((old_path, file));
        Ok(true)
    }

    /// Hands every message written from now on to `tap` too (a live view).
    pub fn set_tap(&mut self, tap: Box<dyn Tap + Send>) {
        self.sink.tap = Some(tap);
    }

    /// The file's channels, in the order a [`Tap`] numbers them.
    pub fn channels(&self) -> Vec<ChannelInfo> {
        self.sink
            .channels
            .iter()
            .map(|c| ChannelInfo {
                topic: c.topic.clone(),
                type_name: c.type_name,
                definition: ros2::definition(c.type_name).unwrap_or_default(),
                every_tick: c.every_tick,
            })
            .collect()
    }

    /// Writes robot `s.robot`'s sample (1-based) to `/robot/<i>/state` at `t_k`.
    pub fn state(&mut self, s: &RobotSample) -> Result<(), BagError> {
        let i = self.robot_index(s.robot, "state")?;
        let log_time = ns(s.tick as f64 * self.period_s);
        let msg = RobotState {
            header: Header::new(log_time, WORLD_FRAME),
            tick: s.tick,
            t_s: s.t_s,
            position: s.position,
            velocity: s.velocity,
            force_n: s.force_n,
            robot: s.robot,
            flags: s.flags,
            published_ns: s.published_ns,
            epoch_ns: s.epoch_ns,
            applied_answers: s.applied_answers,
            law_state: law_words(&s.law_state),
            force_integral_ns: s.force_integral_ns,
            force_integral_world_ns: s.force_integral_world_ns,
        };
        self.sink.write(self.layout.state(i), log_time, stamp_or(s.published_ns, log_time), &msg)
    }

    /// Writes robot `c.robot`'s command (1-based) to `/robot/<i>/command` at
    /// `t_{k+1} = (answers_tick + 1) T`: the command acts from `t_{k+1}` on.
    pub fn command(&mut self, c: &RobotCommand) -> Result<(), BagError> {
        let i = self.robot_index(c.robot, "command")?;
        let log_time = ns(c.answers_tick.saturating_add(1) as f64 * self.period_s);
        let msg = RobotCommandMsg {
            header: Header::new(log_time, WORLD_FRAME),
            answers_tick: c.answers_tick,
            force_n: c.force_n,
            t_local_s: c.t_local_s,
            robot: c.robot,
            flags: c.flags,
            received_ns: c.received_ns,
            sent_ns: c.sent_ns,
            wake_latency_ns: c.wake_latency_ns,
            allocations: c.allocations,
            law_state: law_words(&c.law_state),
        };
        self.sink.write(self.layout.command(i), log_time, stamp_or(c.sent_ns, log_time), &msg)
    }

    /// Writes the plant's telemetry to `/plant/telemetry` at `t_k`, with the first `t.robots`
    /// entries of its per-robot arrays.
    pub fn telemetry(&mut self, t: &PlantTelemetry) -> Result<(), BagError> {
        let robots = t.robots as usize;
        if robots > MAX_RT_ROBOTS {
            return Err(BagError::TooManyRobots {
                path: self.sink.path.clone(),
                what: "telemetry",
                robots,
                max: MAX_RT_ROBOTS,
            });
        }
        let log_time = ns(t.t_s);
        let truths = (0..robots).map(|i| RobotTruth {
            robot: i as u32 + 1,
            applied_n: t.applied_n[i],
            true_force_n: t.true_force_n[i],
            late: t.late[i],
            rejected: t.rejected[i],
            safe: t.safe[i] != 0,
            applied_answers: t.applied_answers[i],
        });
        let msg = PlantTelemetryMsg {
            header: Header::new(log_time, WORLD_FRAME),
            tick: t.tick,
            t_s: t.t_s,
            flags: t.flags,
            pose: t.pose,
            velocity: t.velocity,
            deadline_ns: t.deadline_ns,
            wake_latency_ns: t.wake_latency_ns,
            commands_taken_ns: t.commands_taken_ns,
            published_ns: t.published_ns,
            previous_compute_ns: t.previous_compute_ns,
            overruns: t.overruns,
            slip_ns: t.slip_ns,
            stall_delay_ns: t.stall_delay_ns,
            allocations: t.allocations,
            robots: Seq::new(truths, robots),
        };
        self.sink.write(self.layout.telemetry(), log_time, stamp_or(t.published_ns, log_time), &msg)
    }

    /// Writes an event of the run to `/events` at `t_s`: `kind` a short machine-readable word
    /// (`start`, `late`, `safe-mode`, `fault`, `stop`, …), `robot` the robot (1-based) it is
    /// about if any, `text` a human-readable message.
    pub fn event(&mut self, tick: u64, t_s: f64, kind: &str, robot: Option<u32>, text: &str) -> Result<(), BagError> {
        let log_time = ns(t_s);
        let msg = EventMsg {
            header: Header::new(log_time, WORLD_FRAME),
            tick,
            t_s,
            kind: kind.into(),
            robot: robot.unwrap_or(0),
            text: text.into(),
        };
        self.sink.write(self.layout.events(), log_time, log_time, &msg)
    }

    /// Ticks between two frames of the drawn topics (the [`VISUAL_PERIOD_S`] grid): a caller
    /// that hands ticks to [`BagWriter::visuals`] from elsewhere copies only these.
    pub fn visual_every(&self) -> u64 {
        self.visual_every
    }

    /// Writes what tools draw for tick `tick` — `/tf`, `/load/pose`, `/load/desired`, each
    /// robot's wrench and `/scene` — if `tick` falls on the [`VISUAL_PERIOD_S`] grid (and
    /// `/tf_static` before the first of them in this file). `load` is the load's pose at `t_k`
    /// `(θ, x, y)`, NaN when the plant has no ground truth (then no `load` frame, no
    /// `/load/pose`, no outline, no `/tf_static`: each `grasp_<i>` is in `/tf`, from `world` at
    /// robot i's reading), `samples` every robot's sample of the tick.
    pub fn visuals(&mut self, tick: u64, load: &[f64; 3], samples: &[RobotSample]) -> Result<(), BagError> {
        if !tick.is_multiple_of(self.visual_every) {
            return Ok(());
        }
        let log_time = ns(tick as f64 * self.period_s);
        // A plant without ground truth gives the load as NaN: its frame, pose and outline are
        // then left out (the telemetry's flag says why), and each grasp frame hangs from the
        // world at its robot's reading (the robot holds the load there) instead of from the load.
        let known = load.iter().all(|v| v.is_finite());
        self.ground_truth &= known;
        if !self.static_written && known {
            self.static_written = true;
            self.tf_static(log_time)?;
        }
        let desired: [f64; 3] = self.trajectory.pose(tick as f64 * self.period_s).into();
        let both = [(LOAD_FRAME, load), (LOAD_DESIRED_FRAME, &desired)];
        let frames = if known { &both[..] } else { &both[1..] };
        let wrists = if known { &[][..] } else { samples };
        for s in wrists {
            self.robot_index(s.robot, "state")?;
        }
        let grasp_frames = &self.geometry.grasp_frames;
        let tf = ros2::TfSeqMessage {
            transforms: Seq::new(
                frames
                    .iter()
                    .map(|&(child, p)| TransformStamped {
                        header: Header::new(log_time, WORLD_FRAME),
                        child_frame_id: child.into(),
                        transform: Transform::planar(p),
                    })
                    .chain(wrists.iter().map(|s| TransformStamped {
                        header: Header::new(log_time, WORLD_FRAME),
                        child_frame_id: grasp_frames[s.robot as usize - 1].as_str().into(),
                        transform: Transform::planar(&s.position),
                    })),
                frames.len() + wrists.len(),
            ),
        };
        self.sink.write(self.layout.tf(), log_time, log_time, &tf)?;
        let poses = [(self.layout.load_pose(), load), (self.layout.load_desired(), &desired)];
        for &(channel, p) in if known { &poses[..] } else { &poses[1..] } {
            let msg = PoseStamped { header: Header::new(log_time, WORLD_FRAME), pose: Pose::planar(p) };
            self.sink.write(channel, log_time, log_time, &msg)?;
        }
        for s in samples {
            let i = self.robot_index(s.robot, "state")?;
            // The sensor's world-frame reading in the grasp frame, which turns with the wrist.
            let (sin, cos) = s.position[0].sin_cos();
            let (fx, fy) = (s.force_n[1], s.force_n[2]);
            let wrench = Wrench {
                force: Vector3 { x: cos * fx + sin * fy, y: -sin * fx + cos * fy, z: 0.0 },
                torque: Vector3 { x: 0.0, y: 0.0, z: s.force_n[0] },
            };
            let msg = WrenchStamped { header: Header::new(log_time, &self.geometry.grasp_frames[i]), wrench };
            self.sink.write(self.layout.wrench(i), log_time, log_time, &msg)?;
        }
        self.scene(log_time, samples, known)
    }

    /// `/tf_static`: `load` → each robot's grasp frame.
    fn tf_static(&mut self, log_time: u64) -> Result<(), BagError> {
        let geometry = &self.geometry;
        let n = geometry.grasps.len();
        let msg = ros2::TfSeqMessage {
            transforms: Seq::new(
                geometry.grasps.iter().zip(&geometry.grasp_frames).map(|(g, frame)| TransformStamped {
                    header: Header::new(log_time, LOAD_FRAME),
                    child_frame_id: frame.as_str().into(),
                    transform: Transform { translation: *g, rotation: ros2::Quaternion::default() },
                }),
                n,
            ),
        };
        self.sink.write(self.layout.tf_static(), log_time, log_time, &msg)
    }

    /// `/scene`: the load's outline (in `load`) and its desired outline (in `load_desired`),
    /// the desired path, every robot at its grasp, and each robot's measured force as an arrow
    /// from its grasp point ([`FORCE_ARROW_M_PER_N`]).
    fn scene(&mut self, log_time: u64, samples: &[RobotSample], load_known: bool) -> Result<(), BagError> {
        const LOAD: ColorRgba = ColorRgba { r: 0.2, g: 0.5, b: 0.9, a: 1.0 };
        const DESIRED: ColorRgba = ColorRgba { r: 0.6, g: 0.6, b: 0.6, a: 0.6 };
        const ROBOT: ColorRgba = ColorRgba { r: 0.95, g: 0.6, b: 0.1, a: 1.0 };
        const FORCE: ColorRgba = ColorRgba { r: 0.85, g: 0.15, b: 0.15, a: 1.0 };
        let g = &self.geometry;
        let (frame, drawn): (&str, &[Point]) =
            if load_known { (LOAD_FRAME, g.outline.as_slice()) } else { (WORLD_FRAME, &[]) };
        let outline = line_strip(Header::new(log_time, frame), "load", 0.01, LOAD, drawn);
        let desired = line_strip(Header::new(log_time, LOAD_DESIRED_FRAME), "load_desired", 0.01, DESIRED, &g.outline);
        let path = line_strip(Header::new(log_time, WORLD_FRAME), "path", 0.005, DESIRED, &g.path);
        let at = |s: &RobotSample| Point { x: s.position[1], y: s.position[2], z: 0.0 };
        let robots = Marker::new(
            Header::new(log_time, WORLD_FRAME),
            "robots",
            0,
            ros2::SPHERE_LIST,
            Vector3 { x: 0.05, y: 0.05, z: 0.05 },
            ROBOT,
            Seq::new(samples.iter().map(at), samples.len()),
        );
        let arrows = samples.iter().map(|s| {
            let from = at(s);
            let to = Point {
                x: from.x + FORCE_ARROW_M_PER_N * s.force_n[1],
                y: from.y + FORCE_ARROW_M_PER_N * s.force_n[2],
                z: 0.0,
            };
            Marker::new(
                Header::new(log_time, WORLD_FRAME),
                "force",
                s.robot as i32,
                ros2::ARROW,
                Vector3 { x: 0.01, y: 0.02, z: 0.0 },
                FORCE,
                Seq::new([from, to].into_iter(), 2),
            )
        });
        let msg = ros2::MarkerArrayOf { outline, desired, path, robots, arrows: Seq::new(arrows, samples.len()) };
        self.sink.write(self.layout.scene(), log_time, log_time, &msg)
    }

    /// Messages written so far (all channels).
    pub fn messages(&self) -> u64 {
        self.sink.messages
    }

    /// Finishes the file: writes the last chunk, the summary section (statistics, indexes) and
    /// the footer, then flushes and syncs it to disk — and every file a split recording closed
    /// before it.
    pub fn finish(self) -> Result<(), BagError> {
        let Sink { writer, path, .. } = self.sink;
        let file = close_file(writer, &path, self.ground_truth)?;
        let closed = self.split.map(|s| s.closed).unwrap_or_default();
        for (path, file) in closed.into_iter().chain([(path, file)]) {
            file.sync_all().map_err(|source| BagError::Flush { path, source })?;
        }
        Ok(())
    }

    fn robot_index(&self, robot: u32, kind: &'static str) -> Result<usize, BagError> {
        let robots = self.layout.robots;
        match (robot as usize).checked_sub(1) {
            Some(i) if i < robots => Ok(i),
            _ => Err(BagError::UnknownRobot { path: self.sink.path.clone(), kind, robot, robots }),
        }
    }
}

/// Where a [`BagWriter`]'s messages go: the MCAP writer and its channels, the reused CDR
/// buffer, the tap — apart from the scene's geometry, so that a message can borrow that while
/// it is written.
struct Sink {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    channels: Vec<Channel>,
    messages: u64,
    /// About the bytes written to this file so far: every message's data and record.
    bytes: u64,
    cdr: Cdr,
    tap: Option<Box<dyn Tap + Send>>,
}

/// A message record's bytes beside its data (opcode, length, channel, sequence, two times),
/// and its entry in its chunk's message index.
const MESSAGE_OVERHEAD_BYTES: u64 = 31 + 16;

impl Sink {
    /// Encodes `msg` and writes it to channel `index`, and to the tap if it wants it.
    fn write<T: serde::Serialize>(
        &mut self,
        index: usize,
        log_time: u64,
        publish_time: u64,
        msg: &T,
    ) -> Result<(), BagError> {
        let channel = &mut self.channels[index];
        let data = match self.cdr.encode(msg) {
            Ok(data) => data,
            Err(source) => {
                return Err(BagError::Encode { path: self.path.clone(), topic: channel.topic.clone(), source })
            }
        };
        let header = MessageHeader { channel_id: channel.id, sequence: channel.sequence, log_time, publish_time };
        channel.sequence = channel.sequence.wrapping_add(1);
        if let Some(tap) = self.tap.as_ref().filter(|t| t.wanted(index)) {
            tap.offer(index, log_time, data);
        }
        match self.writer.write_to_known_channel(&header, data) {
            Ok(()) => {
                self.messages += 1;
                self.bytes += data.len() as u64 + MESSAGE_OVERHEAD_BYTES;
                Ok(())
            }
            Err(source) => {
                Err(BagError::Mcap { path: self.path.clone(), context: format!("writing {}", channel.topic), source })
            }
        }
    }
}

/// A line strip marker through `points`, `width_m` wide, in `header`'s frame.
fn line_strip<'a>(
    header: Header<'a>,
    ns: &'a str,
    width_m: f64,
    color: ColorRgba,
    points: &'a [Point],
) -> Marker<'a, Seq<std::iter::Copied<std::slice::Iter<'a, Point>>>> {
    let width = Vector3 { x: width_m, y: 0.0, z: 0.0 };
    Marker::new(header, ns, 0, ros2::LINE_STRIP, width, color, Seq::new(points.iter().copied(), points.len()))
}

/// The law's rejoin words as the message carries them.
fn law_words(w: &[f64; LAW_STATE_LEN]) -> [f64; 8] {
    let mut out = [0.0; 8];
    out[..LAW_STATE_LEN.min(8)].copy_from_slice(&w[..LAW_STATE_LEN.min(8)]);
    out
}

/// Seconds to whole nanoseconds (rounded; negative and NaN give 0, huge values saturate).
fn ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

/// A monotonic stamp, or `fallback` where the message has none (0).
fn stamp_or(stamp_ns: u64, fallback: u64) -> u64 {
    if stamp_ns != 0 {
        stamp_ns
    } else {
        fallback
    }
}

// ---------------------------------------------------------------------------------------------
// The bag directory.

/// The file of recorder instance `instance` (1: `recording.mcap`, then `recording.2.mcap`, …:
/// an MCAP file cannot be appended to, so a restarted recorder writes the bag's next part):
/// its first, [`part_name`]`(instance, 1)`.
pub fn file_name(instance: u32) -> String {
    part_name(instance, 1)
}

/// The `split`-th file (1-based) of recorder instance `instance` (1-based): `recording.mcap`
/// (1, 1), `recording.<instance>.mcap` (its first), `recording.<instance>.<split>.mcap` (the
/// files it went on in when it split the recording, [`BagWriter::split_files`]).
pub fn part_name(instance: u32, split: u32) -> String {
    match (instance.max(1), split.max(1)) {
        (1, 1) => "recording.mcap".into(),
        (i, 1) => format!("recording.{i}.mcap"),
        (i, j) => format!("recording.{i}.{j}.mcap"),
    }
}

/// The instance and split a bag file's name says ([`part_name`]'s inverse).
pub fn part_of(name: &str) -> Option<(u32, u32)> {
    let middle = name.strip_prefix("recording")?.strip_suffix(".mcap")?;
    if middle.is_empty() {
        return Some((1, 1));
    }
    let mut numbers = middle.strip_prefix('.')?.split('.').map(|n| n.parse::<u32>().ok().filter(|&n| n >= 1));
    let instance = numbers.next()??;
    let split = numbers.next().unwrap_or(Some(1))?;
    numbers.next().is_none().then_some((instance, split))
}

/// The bag's files in a run directory, in the order they were written (`recording.mcap`,
/// `recording.1.2.mcap`, …, `recording.2.mcap`, …, `recording.10.mcap`).
pub fn bag_files(dir: &Path) -> io::Result<Vec<PathBuf>> {
    let mut files: Vec<((u32, u32), PathBuf)> = std::fs::read_dir(dir)?
        .flatten()
        .filter_map(|e| {
            let name = e.file_name();
            part_of(name.to_str()?).map(|k| (k, e.path()))
        })
        .collect();
    files.sort();
    Ok(files.into_iter().map(|(_, p)| p).collect())
}

/// Writes the bag directory's `metadata.yaml` from its files as they are now (each file's
/// summary: topics, counts, times), with `custom` as its `custom_data` (the run's scenario,
/// mode, period, …), as rosbag2 lists a split bag's parts. Returns what it wrote.
pub fn write_metadata(dir: &Path, custom: &[(&str, &str)]) -> Result<crate::bag_metadata::BagMetadata, BagError> {
    let files = bag_files(dir).map_err(|source| BagError::Io { path: dir.into(), source })?;
    let names: Vec<String> =
        files.iter().filter_map(|p| p.file_name().and_then(|n| n.to_str()).map(str::to_string)).collect();
    let mut meta = crate::bag_metadata::from_mcap_files(dir, &names)?;
    meta.custom_data = custom.iter().map(|&(k, v)| (k.to_string(), v.to_string())).collect();
    meta.write(dir)?;
    Ok(meta)
}

// ---------------------------------------------------------------------------------------------
// Reading back.

/// Reads `path` whole and checks that it is a ROS 2 bag file of this project ([`BagError::NotABag`]
/// otherwise): its header's profile is `ros2` and its channels carry CDR.
pub fn read_bag_file(path: &Path) -> Result<Vec<u8>, BagError> {
    let bytes = std::fs::read(path).map_err(|source| BagError::Io { path: path.into(), source })?;
    check_bag(path, &bytes)?;
    Ok(bytes)
}

/// Checks the bytes of an MCAP file: a ROS 2 bag, or [`BagError::NotABag`] naming what it is.
pub fn check_bag(path: &Path, bytes: &[u8]) -> Result<(), BagError> {
    let not = |found: String| BagError::NotABag { path: path.into(), found };
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(not("not an MCAP file".into()));
    }
    let profile = mcap::read::LinearReader::new(bytes).ok().and_then(|mut r| r.next()).and_then(|r| r.ok()).and_then(
        |r| match r {
            mcap::records::Record::Header(h) => Some(h.profile),
            _ => None,
        },
    );
    match profile {
        Some(p) if p == PROFILE => Ok(()),
        Some(p) => {
            // The JSON recording had no profile (or `cotransport` after a repair), JSON messages.
            let json = mcap::MessageStream::new(bytes)
                .ok()
                .and_then(|mut s| s.next())
                .and_then(|m| m.ok())
                .is_some_and(|m| m.channel.message_encoding == "json");
            let what = if json { ", JSON messages: cotransport's recording before the ROS 2 bag" } else { "" };
            Err(not(format!("MCAP profile {p:?}{what}")))
        }
        None => Err(not("an MCAP file without a readable header".into())),
    }
}

/// Calls `f(topic, log_time_ns, data)` for every message of the bag file `path`, in file order.
pub fn for_each_message(
    path: &Path,
    mut f: impl FnMut(&str, u64, &[u8]) -> Result<(), BagError>,
) -> Result<(), BagError> {
    let bytes = read_bag_file(path)?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|source| BagError::Mcap {
        path: path.into(),
        context: "reading the recording".into(),
        source,
    })?;
    for m in stream {
        let m =
            m.map_err(|source| BagError::Mcap { path: path.into(), context: "reading a message".into(), source })?;
        f(&m.channel.topic, m.log_time, &m.data)?;
    }
    Ok(())
}

/// The last tick that the bag files `paths` (the earlier parts of a bag, possibly cut by a
/// killed writer) hold whole for every per-tick topic (each robot's state and the telemetry):
/// the smallest, over those topics, of the newest tick each holds; a cut file counts up to its
/// last complete chunk. A restarted recorder writes its part from the tick after it — never
/// leaving a gap, at worst repeating what the cut chunk had lost. `None` when a topic has no
/// message yet (record everything).
pub fn last_tick_held(paths: &[PathBuf], robots: usize, period_s: f64) -> Option<u64> {
    let mut newest: BTreeMap<String, u64> = BTreeMap::new();
    for path in paths {
        let Ok(bytes) = std::fs::read(path) else { continue };
        if check_bag(path, &bytes).is_err() {
            continue;
        }
        let Ok(stream) = mcap::MessageStream::new(&bytes) else { continue };
        // A cut file ends in an error: what came before it is whole.
        for m in stream.map_while(Result::ok) {
            let topic = m.channel.topic.as_str();
            if topic == TELEMETRY_TOPIC || topic.ends_with("/state") {
                let t = newest.entry(topic.to_string()).or_insert(0);
                *t = (*t).max(m.log_time);
            }
        }
    }
    if newest.len() < robots + 1 {
        return None;
    }
    let oldest = newest.values().copied().min()?;
    Some((oldest as f64 / 1e9 / period_s).round() as u64)
}

/// The robots' messages of one or more recordings, read back exactly: per robot (0-based), its
/// samples and the commands its controller sent, each sorted by tick, as `cotransport replay`
/// feeds them to a law.
#[derive(Clone, Debug, Default)]
pub struct RobotMessages {
    /// Robot `i`'s samples, by tick (one per tick; a tick recorded twice keeps the first).
    pub states: Vec<Vec<RobotSample>>,
    /// Robot `i`'s controller's commands in the order they answer (one per answered tick).
    pub commands: Vec<Vec<RobotCommand>>,
}

/// Reads the robots' states and commands of the bag files `paths` (a run's recording, and
/// those of its restarted recorders), for `robots` robots.
pub fn read_robot_messages(paths: &[PathBuf], robots: usize) -> Result<RobotMessages, BagError> {
    let mut out = RobotMessages { states: vec![Vec::new(); robots], commands: vec![Vec::new(); robots] };
    for path in paths {
        for_each_message(path, |topic, _, data| {
            let (is_state, is_command) = (topic.ends_with("/state"), topic.ends_with("/command"));
            if !(is_state || is_command) {
                return Ok(());
            }
            let what = if is_state { ros2::ROBOT_STATE } else { ros2::ROBOT_COMMAND };
            let bad = |source| BagError::BadMessage { path: path.clone(), topic: topic.to_string(), what, source };
            let unknown = |robot: u32, kind| BagError::UnknownRobot { path: path.clone(), kind, robot, robots };
            if is_state {
                let s = sample_from_msg(&ros2::decode(data).map_err(bad)?);
                let i = (s.robot as usize)
                    .checked_sub(1)
                    .filter(|&i| i < robots)
                    .ok_or_else(|| unknown(s.robot, "state"))?;
                out.states[i].push(s);
            } else {
                let c = command_from_msg(&ros2::decode(data).map_err(bad)?);
                let i = (c.robot as usize)
                    .checked_sub(1)
                    .filter(|&i| i < robots)
                    .ok_or_else(|| unknown(c.robot, "command"))?;
                out.commands[i].push(c);
            }
            Ok(())
        })?;
    }
    for s in &mut out.states {
        s.sort_by_key(|s| s.tick);
        s.dedup_by_key(|s| s.tick);
    }
    for c in &mut out.commands {
        c.sort_by_key(|c| c.answers_tick);
        c.dedup_by_key(|c| c.answers_tick);
    }
    Ok(out)
}

/// The telemetry of a bag file, in file order (ticks as recorded).
pub fn read_telemetry(path: &Path) -> Result<Vec<PlantTelemetryMsg<'static, Vec<RobotTruth>>>, BagError> {
    let mut out = Vec::new();
    for_each_message(path, |topic, _, data| {
        if topic == TELEMETRY_TOPIC {
            let m: PlantTelemetryMsg<'_, Vec<RobotTruth>> = ros2::decode(data).map_err(|source| {
                BagError::BadMessage { path: path.into(), topic: topic.into(), what: ros2::PLANT_TELEMETRY, source }
            })?;
            out.push(PlantTelemetryMsg {
                header: Header { stamp: m.header.stamp, frame_id: m.header.frame_id.into_owned().into() },
                ..m
            });
        }
        Ok(())
    })?;
    Ok(out)
}

pub(crate) fn sample_from_msg(m: &RobotState<'_>) -> RobotSample {
    let mut law_state = [0.0; LAW_STATE_LEN];
    law_state.copy_from_slice(&m.law_state[..LAW_STATE_LEN]);
    RobotSample {
        tick: m.tick,
        t_s: m.t_s,
        position: m.position,
        velocity: m.velocity,
        force_n: m.force_n,
        robot: m.robot,
        flags: m.flags,
        published_ns: m.published_ns,
        epoch_ns: m.epoch_ns,
        applied_answers: m.applied_answers,
        law_state,
        force_integral_ns: m.force_integral_ns,
        force_integral_world_ns: m.force_integral_world_ns,
    }
}

fn command_from_msg(m: &RobotCommandMsg<'_>) -> RobotCommand {
    let mut law_state = [0.0; LAW_STATE_LEN];
    law_state.copy_from_slice(&m.law_state[..LAW_STATE_LEN]);
    RobotCommand {
        answers_tick: m.answers_tick,
        force_n: m.force_n,
        t_local_s: m.t_local_s,
        robot: m.robot,
        flags: m.flags,
        received_ns: m.received_ns,
        sent_ns: m.sent_ns,
        wake_latency_ns: m.wake_latency_ns,
        allocations: m.allocations,
        law_state,
    }
}

/// Makes a recording file whose writer was killed readable again: an MCAP file without its
/// summary section (the recorder died before `finish`) has its complete chunks read back, in
/// order, and rewritten as a complete file with the same schemas, channels and profile. A
/// complete file is left alone. Returns the messages kept.
pub fn repair(path: &Path) -> Result<u64, BagError> {
    let bytes = read_bag_file(path)?;
    let mcap_err =
        |context: &str, source: McapError| BagError::Mcap { path: path.to_path_buf(), context: context.into(), source };
    let mut messages = Vec::new();
    let mut complete = true;
    match mcap::MessageStream::new(&bytes) {
        Ok(stream) => {
            for m in stream {
                match m {
                    Ok(m) => messages.push(m),
                    Err(_) => {
                        complete = false;
                        break;
                    }
                }
            }
        }
        Err(e) => return Err(mcap_err("reading the recording", e)),
    }
    if complete && mcap::Summary::read(&bytes).ok().flatten().is_some() {
        return Ok(messages.len() as u64);
    }
    let tmp = path.with_extension("repaired");
    let file = File::create(&tmp).map_err(|source| BagError::Io { path: tmp.clone(), source })?;
    let mut w = WriteOptions::new()
        .profile(PROFILE)
        .compression(COMPRESSION)
        .library(format!("cotransport/{} ({}), repaired", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER))
        .create(BufWriter::new(file))
        .map_err(|e| mcap_err("creating the repaired file", e))?;
    for m in &messages {
        w.write(m).map_err(|e| mcap_err("rewriting a message", e))?;
    }
    w.finish().map_err(|e| mcap_err("finishing the repaired file", e))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(|source| BagError::Flush { path: path.to_path_buf(), source })?;
    Ok(messages.len() as u64)
}

/// The simulator's recording: every robot's sample and command, the plant's telemetry and what
/// tools draw, tick by tick, in the real-time recorder's layout (`recording.mcap` of a
/// `cotransport sim` run), so a simulated run is read, drawn and replayed as a real-time one
/// is. The first write error is kept and returned by [`SimRecording::finish`].
pub struct SimRecording {
    log: BagWriter,
    error: Option<BagError>,
}

impl SimRecording {
    /// A recording at `path` of `scenario`'s robots.
    pub fn create(path: &Path, scenario: &Scenario) -> Result<Self, BagError> {
        let robots = scenario.robots.len().to_string();
        let period = scenario.period_s.to_string();
        let meta = [
            ("scenario", scenario.name.as_str()),
            ("mode", "sim"),
            ("robots", robots.as_str()),
            ("period_s", period.as_str()),
            ("scenario_toml", scenario.text.as_str()),
        ];
        Ok(Self { log: BagWriter::create(path, scenario, &meta)?, error: None })
    }

    /// Closes the file; the first error of the run, if any.
    pub fn finish(self) -> Result<(), BagError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        self.log.finish()
    }
}

impl Observer for SimRecording {
    fn observe(&mut self, view: &TickView<'_>) {
        if self.error.is_some() {
            return;
        }
        let mut write = || -> Result<(), BagError> {
            if let Some(t) = view.telemetry {
                self.log.telemetry(t)?;
            }
            for s in view.samples {
                self.log.state(s)?;
            }
            for c in view.sent.iter().flatten() {
                self.log.command(c)?;
            }
            self.log.visuals(view.tick, &view.load.pose.into(), view.samples)
        };
        if let Err(e) = write() {
            self.error = Some(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_names_sort_in_the_order_they_were_written() {
        for (instance, split) in [(1, 1), (1, 2), (1, 10), (2, 1), (2, 3), (12, 1)] {
            assert_eq!(part_of(&part_name(instance, split)), Some((instance, split)));
        }
        assert_eq!(part_name(1, 1), "recording.mcap");
        assert_eq!(part_name(2, 1), file_name(2));
        for bad in
            ["recording.0.mcap", "recording.1.0.mcap", "recording.1.2.3.mcap", "recording..mcap", "recording.x.mcap"]
        {
            assert_eq!(part_of(bad), None, "{bad}");
        }
        let tmp = tempfile::tempdir().unwrap();
        let written = [(1, 1), (1, 2), (1, 9), (1, 10), (2, 1), (2, 2), (10, 1)];
        for &(i, j) in written.iter().rev() {
            std::fs::write(tmp.path().join(part_name(i, j)), b"").unwrap();
        }
        std::fs::write(tmp.path().join("recording.mcap.tmp"), b"").unwrap();
        let names: Vec<String> = bag_files(tmp.path())
            .unwrap()
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap().to_string())
            .collect();
        assert_eq!(names, written.map(|(i, j)| part_name(i, j)));
    }

    /// A split recording: files of about the size asked, each a whole bag file on its own (its
    /// schemas, channels, metadata and summary), every message in exactly one of them, in order,
    /// sequence numbers going on across files; the MCAP writer's per-chunk index is bounded by
    /// the file, not the run.
    #[test]
    fn a_split_recording_is_whole_files_of_the_size_asked_holding_every_message_once() {
        let s = Scenario::load("paper-trapezoid").unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let first = tmp.path().join(file_name(1));
        let mut w = BagWriter::create(&first, &s, &[("scenario", "paper-trapezoid")]).unwrap();
        let max_file_bytes = 3 << 20;
        w.split_files(max_file_bytes, 1);
        let (ticks, mut rolls) = (20_000u64, 0);
        for k in 0..ticks {
            w.telemetry(&PlantTelemetry { tick: k, t_s: k as f64 * 1e-3, robots: 3, ..Default::default() }).unwrap();
            for r in 1..=3 {
                w.state(&RobotSample { tick: k, t_s: k as f64 * 1e-3, robot: r, ..Default::default() }).unwrap();
                w.command(&RobotCommand { answers_tick: k, robot: r, ..Default::default() }).unwrap();
            }
            if k % 10 == 9 {
                rolls += u32::from(w.roll_if_full().unwrap());
            }
        }
        let messages = w.messages();
        w.finish().unwrap();
        let files = bag_files(tmp.path()).unwrap();
        assert!(rolls >= 3, "{rolls} rolls");
        assert_eq!(files.len(), rolls as usize + 1);
        let (mut total, mut last_time, mut sequences) = (0u64, 0u64, BTreeMap::<String, u32>::new());
        for (n, path) in files.iter().enumerate() {
            let size = std::fs::metadata(path).unwrap().len();
            let last = n + 1 == files.len();
            assert!(
                last || (size >= max_file_bytes && size < max_file_bytes + (2 << 20)),
                "{}: {size} B",
                path.display()
            );
            let bytes = read_bag_file(path).unwrap();
            let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
            assert_eq!(summary.channels.len(), topics(3).len(), "{}", path.display());
            assert!(summary.chunk_indexes.len() <= 4, "{}: {} chunks", path.display(), summary.chunk_indexes.len());
            let names: Vec<String> = summary.metadata_indexes.iter().map(|m| m.name.clone()).collect();
            assert_eq!(names, [METADATA_NAME, METADATA_GROUND_TRUTH], "{}", path.display());
            let mut file_end = 0;
            for m in mcap::MessageStream::new(&bytes).unwrap() {
                let m = m.unwrap();
                assert!(m.log_time >= last_time, "{}: a file starts where the one before ends", path.display());
                file_end = file_end.max(m.log_time);
                let next = sequences.entry(m.channel.topic.clone()).or_insert(0);
                assert_eq!(m.sequence, *next, "{}: sequence numbers go on", m.channel.topic);
                *next += 1;
                total += 1;
            }
            last_time = file_end;
        }
        assert_eq!(total, messages);
        assert_eq!(total, ticks * 7);
    }
}
