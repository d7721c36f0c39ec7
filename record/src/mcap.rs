//! The recorder's MCAP file: every message of a real-time run, for Foxglove and for scripts.
//!
//! One file holds one run. Its channels are `/robot/<i>/state` ([`RobotSample`]) and
//! `/robot/<i>/command` ([`RobotCommand`]) for each robot `i` in `1..=robots`,
//! `/plant/telemetry` ([`PlantTelemetry`]) and `/events` (free-form events of the run). Messages
//! are JSON (`message_encoding = "json"`) described by JSON Schemas (`encoding = "jsonschema"`),
//! so Foxglove shows and plots every field without any extension. The run's description
//! (scenario, domain, mode, the scenario's TOML text, …) is a Metadata record named
//! [`METADATA_NAME`]. Chunks are LZ4-compressed and indexed, and the file ends with a summary
//! (statistics, channel, chunk and metadata indexes), so readers can seek.
//!
//! Times: a message's log time is its *simulated* time in nanoseconds (`t_k = k T`; for a
//! command, the start of the step it acts on, `t_{k+1}`), its publish time is its
//! `CLOCK_MONOTONIC` stamp, or the log time when the message has none (the simulator).
//! `docs/RECORDING.md` documents every field and unit and shows how to read a file.
//!
//! The JSON is built by hand into one reused buffer (no allocation per message): field names
//! are the Rust field names, planar vectors are objects (`{"theta","x","y"}` for poses and
//! velocities, `{"tau","fx","fy"}` for forces), floats are written in their shortest exact form
//! (ryu) and non-finite floats as `null`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use cotransport_runtime::{PlantTelemetry, RobotCommand, RobotSample, LAW_STATE_LEN, MAX_RT_ROBOTS};
use cotransport_scenario::Scenario;
use cotransport_sim::{Observer, TickView};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, McapError, WriteOptions};
use serde_json::{json, Map, Value};

/// The keys of a message's `law_state` words, in order (the built-in force law's rejoin state
/// `(z_τ, z_x, z_y, k_f, I_τ, I_x, I_y)`; the last word is unused).
const LAW_STATE_KEYS: [&str; 7] = ["z_tau", "z_x", "z_y", "kf", "integral_tau", "integral_x", "integral_y"];

/// Name of the Metadata record that describes the run.
pub const METADATA_NAME: &str = "cotransport";
/// Topic of the plant's telemetry.
pub const TELEMETRY_TOPIC: &str = "/plant/telemetry";
/// Topic of the run's events.
pub const EVENTS_TOPIC: &str = "/events";
/// `message_encoding` of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// `encoding` of every schema.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Schema name of `/robot/<i>/state`.
pub const STATE_SCHEMA: &str = "cotransport.RobotSample";
/// Schema name of `/robot/<i>/command`.
pub const COMMAND_SCHEMA: &str = "cotransport.RobotCommand";
/// Schema name of `/plant/telemetry`.
pub const TELEMETRY_SCHEMA: &str = "cotransport.PlantTelemetry";
/// Schema name of `/events`.
pub const EVENT_SCHEMA: &str = "cotransport.Event";
/// Most robots one file can carry (two channels each, MCAP channel ids are 16-bit).
pub const MAX_ROBOTS: usize = 32_000;

/// Target uncompressed chunk size: about 20 ms of a 64-robot, 1 kHz run (~55 MB/s of JSON).
/// Foxglove loads a time range chunk by chunk, and larger chunks barely compress better but make
/// the writer stall longer when one is closed (measured: docs/BENCHMARKS.md, "Measured reasons in the code").
const CHUNK_SIZE: u64 = 1 << 20;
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

/// What can go wrong writing an MCAP log. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum McapLogError {
    /// The file could not be created.
    #[error("cannot create MCAP log {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// The MCAP writer failed while `context` (an I/O error is wrapped in here too).
    #[error("MCAP log {path}: {context}: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What was being done, e.g. "writing /robot/3/state" or "writing the summary".
        context: String,
        /// The writer's error.
        source: McapError,
    },
    /// Flushing or syncing the finished file failed.
    #[error("MCAP log {path}: flushing to disk: {source}")]
    Flush {
        /// The file.
        path: PathBuf,
        /// Why.
        source: io::Error,
    },
    /// A message read back is not what its channel says (`replay` reads the robots' messages).
    #[error("MCAP log {path}: a message on {topic} is not a cotransport {what}")]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// Its channel.
        topic: String,
        /// What it should be.
        what: &'static str,
    },
    /// A sample or command named a robot the file has no channel for.
    #[error("MCAP log {path}: robot {robot} has no {kind} channel (the log has robots 1..={robots})")]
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
    /// More robots than the file or the message can hold.
    #[error("MCAP log {path}: {what} has {robots} robots, at most {max} are supported")]
    TooManyRobots {
        /// The file.
        path: PathBuf,
        /// "the log" or "telemetry".
        what: &'static str,
        /// Robots asked for.
        robots: usize,
        /// The limit.
        max: usize,
    },
    /// The tick period is not a positive finite number of seconds.
    #[error("MCAP log {path}: tick period {period_s} s is not a positive finite number")]
    InvalidPeriod {
        /// The file.
        path: PathBuf,
        /// The period given.
        period_s: f64,
    },
}

/// A channel and its next sequence number.
#[derive(Clone, Copy, Debug)]
struct Channel {
    id: u16,
    sequence: u32,
}

/// Which channel a message goes to (for the error context).
#[derive(Clone, Copy, Debug)]
enum Slot {
    State(usize),
    Command(usize),
    Telemetry,
    Events,
}

/// An MCAP file being written: see the [module documentation](self) for its layout.
///
/// The log itself allocates nothing per message once its JSON buffer has grown to the largest
/// message (the `mcap` writer's per-chunk message indexes still grow now and then).
/// Call [`McapLog::finish`] at the end: it writes the summary and reports the errors; dropping
/// the log instead still completes the file, but silently.
pub struct McapLog {
    writer: mcap::Writer<BufWriter<File>>,
    path: PathBuf,
    states: Vec<Channel>,
    commands: Vec<Channel>,
    telemetry: Channel,
    events: Channel,
    messages: u64,
    json: String,
    ryu: ryu::Buffer,
}

impl McapLog {
    /// Creates the file at `path` (truncating it), registers the JSON schemas and one channel per
    /// topic: `/robot/<i>/state` and `/robot/<i>/command` for `i` in `1..=robots`,
    /// `/plant/telemetry` and `/events`. `metadata` (e.g. scenario name, domain, mode, the
    /// scenario's TOML text) is written as one MCAP Metadata record named [`METADATA_NAME`]; a
    /// key given twice keeps its last value.
    pub fn create(path: &Path, robots: usize, metadata: &[(&str, &str)]) -> Result<Self, McapLogError> {
        if robots > MAX_ROBOTS {
            return Err(McapLogError::TooManyRobots { path: path.into(), what: "the log", robots, max: MAX_ROBOTS });
        }
        let file = File::create(path).map_err(|source| McapLogError::Create { path: path.into(), source })?;
        let mcap_err = |context: &str| {
            let context = context.to_owned();
            move |source| McapLogError::Mcap { path: path.into(), context, source }
        };
        let options = WriteOptions::new()
            .compression(Some(Compression::Lz4))
            .chunk_size(Some(CHUNK_SIZE))
            .library(format!("cotransport/{} ({})", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER));
        let mut writer =
            options.create(BufWriter::with_capacity(FILE_BUFFER, file)).map_err(mcap_err("writing the header"))?;

        let mut schema = |name: &str, value: Value| {
            let data = serde_json::to_vec_pretty(&value).expect("a serde_json::Value always serializes");
            writer.add_schema(name, SCHEMA_ENCODING, &data).map_err(mcap_err("adding the schemas"))
        };
        let state_schema = schema(STATE_SCHEMA, state_schema())?;
        let command_schema = schema(COMMAND_SCHEMA, command_schema())?;
        let telemetry_schema = schema(TELEMETRY_SCHEMA, telemetry_schema())?;
        let event_schema = schema(EVENT_SCHEMA, event_schema())?;

        let mut channel = |schema: u16, topic: &str, robot: Option<usize>| {
            let meta: BTreeMap<String, String> = robot.map(|i| ("robot".into(), i.to_string())).into_iter().collect();
            writer
                .add_channel(schema, topic, MESSAGE_ENCODING, &meta)
                .map(|id| Channel { id, sequence: 0 })
                .map_err(mcap_err(&format!("adding channel {topic}")))
        };
        let mut states = Vec::with_capacity(robots);
        let mut commands = Vec::with_capacity(robots);
        for i in 1..=robots {
            states.push(channel(state_schema, &state_topic(i), Some(i))?);
            commands.push(channel(command_schema, &command_topic(i), Some(i))?);
        }
        let telemetry = channel(telemetry_schema, TELEMETRY_TOPIC, None)?;
        let events = channel(event_schema, EVENTS_TOPIC, None)?;

        let metadata = Metadata {
            name: METADATA_NAME.into(),
            metadata: metadata.iter().map(|&(k, v)| (k.to_owned(), v.to_owned())).collect(),
        };
        writer.write_metadata(&metadata).map_err(mcap_err("writing the metadata"))?;

        Ok(Self {
            writer,
            path: path.into(),
            states,
            commands,
            telemetry,
            events,
            messages: 0,
            json: String::with_capacity(64 << 10),
            ryu: ryu::Buffer::new(),
        })
    }

    /// Writes robot `s.robot`'s sample (1-based) to `/robot/<i>/state`, at log time
    /// `s.tick · period_s`; `period_s` is the tick period `T` in seconds.
    pub fn state(&mut self, s: &RobotSample, period_s: f64) -> Result<(), McapLogError> {
        self.check_period(period_s)?;
        let index = self.robot_index(s.robot, "state")?;
        let log_time = ns(s.tick as f64 * period_s);
        self.json.clear();
        let mut j = Json { out: &mut self.json, ryu: &mut self.ryu };
        j.raw("{\"tick\":");
        j.u64(s.tick);
        j.raw(",\"t_s\":");
        j.f64(s.t_s);
        j.raw(",\"position\":");
        j.pose(&s.position);
        j.raw(",\"velocity\":");
        j.pose(&s.velocity);
        j.raw(",\"force_n\":");
        j.wrench(&s.force_n);
        j.raw(",\"robot\":");
        j.u64(s.robot.into());
        j.raw(",\"flags\":");
        j.u64(s.flags.into());
        j.raw(",\"published_ns\":");
        j.u64(s.published_ns);
        j.raw(",\"epoch_ns\":");
        j.u64(s.epoch_ns);
        j.raw(",\"applied_answers\":");
        match s.applied_answers {
            u64::MAX => j.raw("null"),
            k => j.u64(k),
        }
        j.raw(",\"law_state\":");
        j.law_state(&s.law_state);
        j.raw(",\"force_integral_ns\":");
        j.wrench(&s.force_integral_ns);
        j.raw(",\"force_integral_world_ns\":");
        j.wrench(&s.force_integral_world_ns);
        j.raw("}");
        self.write(Slot::State(index), log_time, stamp_or(s.published_ns, log_time))
    }

    /// Writes robot `c.robot`'s command (1-based) to `/robot/<i>/command`, at log time
    /// `(c.answers_tick + 1) · period_s`: the command acts from `t_{k+1}` on; `period_s` is the
    /// tick period `T` in seconds.
    pub fn command(&mut self, c: &RobotCommand, period_s: f64) -> Result<(), McapLogError> {
        self.check_period(period_s)?;
        let index = self.robot_index(c.robot, "command")?;
        let log_time = ns(c.answers_tick.saturating_add(1) as f64 * period_s);
        self.json.clear();
        let mut j = Json { out: &mut self.json, ryu: &mut self.ryu };
        j.raw("{\"answers_tick\":");
        j.u64(c.answers_tick);
        j.raw(",\"force_n\":");
        j.wrench(&c.force_n);
        j.raw(",\"t_local_s\":");
        j.f64(c.t_local_s);
        j.raw(",\"robot\":");
        j.u64(c.robot.into());
        j.raw(",\"flags\":");
        j.u64(c.flags.into());
        j.raw(",\"received_ns\":");
        j.u64(c.received_ns);
        j.raw(",\"sent_ns\":");
        j.u64(c.sent_ns);
        j.raw(",\"wake_latency_ns\":");
        j.i64(c.wake_latency_ns);
        j.raw(",\"allocations\":");
        j.u64(c.allocations);
        j.raw(",\"law_state\":");
        j.law_state(&c.law_state);
        j.raw("}");
        self.write(Slot::Command(index), log_time, stamp_or(c.sent_ns, log_time))
    }

    /// Writes the plant's telemetry to `/plant/telemetry` at log time `t.t_s`, with the first
    /// `t.robots` entries of its per-robot arrays (the rest of the fixed-size arrays is unused).
    pub fn telemetry(&mut self, t: &PlantTelemetry) -> Result<(), McapLogError> {
        let robots = t.robots as usize;
        if robots > MAX_RT_ROBOTS {
            return Err(McapLogError::TooManyRobots {
                path: self.path.clone(),
                what: "telemetry",
                robots,
                max: MAX_RT_ROBOTS,
            });
        }
        let log_time = ns(t.t_s);
        self.json.clear();
        let mut j = Json { out: &mut self.json, ryu: &mut self.ryu };
        j.raw("{\"tick\":");
        j.u64(t.tick);
        j.raw(",\"t_s\":");
        j.f64(t.t_s);
        j.raw(",\"flags\":");
        j.u64(t.flags.into());
        j.raw(",\"pose\":");
        j.pose(&t.pose);
        j.raw(",\"velocity\":");
        j.pose(&t.velocity);
        j.raw(",\"deadline_ns\":");
        j.u64(t.deadline_ns);
        j.raw(",\"wake_latency_ns\":");
        j.i64(t.wake_latency_ns);
        j.raw(",\"commands_taken_ns\":");
        j.u64(t.commands_taken_ns);
        j.raw(",\"published_ns\":");
        j.u64(t.published_ns);
        j.raw(",\"previous_compute_ns\":");
        j.u64(t.previous_compute_ns);
        j.raw(",\"overruns\":");
        j.u64(t.overruns);
        j.raw(",\"allocations\":");
        j.u64(t.allocations);
        j.raw(",\"robots\":[");
        for i in 0..robots {
            j.raw(if i == 0 { "{\"robot\":" } else { ",{\"robot\":" });
            j.u64(i as u64 + 1);
            j.raw(",\"applied_n\":");
            j.wrench(&t.applied_n[i]);
            j.raw(",\"true_force_n\":");
            j.wrench(&t.true_force_n[i]);
            j.raw(",\"late\":");
            j.u64(t.late[i].into());
            j.raw(",\"rejected\":");
            j.u64(t.rejected[i].into());
            j.raw(",\"safe\":");
            j.raw(if t.safe[i] != 0 { "true" } else { "false" });
            j.raw(",\"applied_answers\":");
            match t.applied_answers[i] {
                u64::MAX => j.raw("null"),
                k => j.u64(k),
            }
            j.raw("}");
        }
        j.raw("]}");
        self.write(Slot::Telemetry, log_time, stamp_or(t.published_ns, log_time))
    }

    /// Writes an event of the run to `/events` at log time `t_s`: `kind` is a short machine-readable
    /// word (e.g. `start`, `late`, `safe_mode`, `overrun`, `stop`), `robot` the robot (1-based) it
    /// is about if any, `text` a human-readable message. Strings are JSON-escaped.
    pub fn event(
        &mut self,
        tick: u64,
        t_s: f64,
        kind: &str,
        robot: Option<u32>,
        text: &str,
    ) -> Result<(), McapLogError> {
        let log_time = ns(t_s);
        self.json.clear();
        let mut j = Json { out: &mut self.json, ryu: &mut self.ryu };
        j.raw("{\"tick\":");
        j.u64(tick);
        j.raw(",\"t_s\":");
        j.f64(t_s);
        j.raw(",\"kind\":");
        j.string(kind);
        j.raw(",\"robot\":");
        match robot {
            Some(r) => j.u64(r.into()),
            None => j.raw("null"),
        }
        j.raw(",\"text\":");
        j.string(text);
        j.raw("}");
        self.write(Slot::Events, log_time, log_time)
    }

    /// Messages written so far (all channels).
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Finishes the file: writes the last chunk, the summary section (statistics, indexes) and
    /// the footer, then flushes and syncs it to disk.
    pub fn finish(mut self) -> Result<(), McapLogError> {
        let path = std::mem::take(&mut self.path);
        self.writer.finish().map_err(|source| McapLogError::Mcap {
            path: path.clone(),
            context: "writing the summary".into(),
            source,
        })?;
        let file = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| McapLogError::Flush { path: path.clone(), source: e.into_error() })?;
        file.sync_all().map_err(|source| McapLogError::Flush { path, source })
    }

    fn check_period(&self, period_s: f64) -> Result<(), McapLogError> {
        if period_s.is_finite() && period_s > 0.0 {
            Ok(())
        } else {
            Err(McapLogError::InvalidPeriod { path: self.path.clone(), period_s })
        }
    }

    fn robot_index(&self, robot: u32, kind: &'static str) -> Result<usize, McapLogError> {
        let robots = self.states.len();
        match (robot as usize).checked_sub(1) {
            Some(i) if i < robots => Ok(i),
            _ => Err(McapLogError::UnknownRobot { path: self.path.clone(), kind, robot, robots }),
        }
    }

    /// Writes the JSON buffer to `slot`'s channel.
    fn write(&mut self, slot: Slot, log_time: u64, publish_time: u64) -> Result<(), McapLogError> {
        let channel = match slot {
            Slot::State(i) => &mut self.states[i],
            Slot::Command(i) => &mut self.commands[i],
            Slot::Telemetry => &mut self.telemetry,
            Slot::Events => &mut self.events,
        };
        let header = MessageHeader { channel_id: channel.id, sequence: channel.sequence, log_time, publish_time };
        channel.sequence = channel.sequence.wrapping_add(1);
        match self.writer.write_to_known_channel(&header, self.json.as_bytes()) {
            Ok(()) => {
                self.messages += 1;
                Ok(())
            }
            Err(source) => {
                let topic = match slot {
                    Slot::State(i) => state_topic(i + 1),
                    Slot::Command(i) => command_topic(i + 1),
                    Slot::Telemetry => TELEMETRY_TOPIC.into(),
                    Slot::Events => EVENTS_TOPIC.into(),
                };
                Err(McapLogError::Mcap { path: self.path.clone(), context: format!("writing {topic}"), source })
            }
        }
    }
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

/// Appends JSON pieces to a buffer.
struct Json<'a> {
    out: &'a mut String,
    ryu: &'a mut ryu::Buffer,
}

impl Json<'_> {
    #[inline]
    /// The built-in force law's rejoin state `(z_τ, z_x, z_y, k_f, I_τ, I_x, I_y)` as an object.
    fn law_state(&mut self, v: &[f64; LAW_STATE_LEN]) {
        for (i, key) in LAW_STATE_KEYS.iter().enumerate() {
            self.raw(if i == 0 { "{\"" } else { ",\"" });
            self.raw(key);
            self.raw("\":");
            self.f64(v[i]);
        }
        self.raw("}");
    }

    fn raw(&mut self, s: &str) {
        self.out.push_str(s);
    }

    /// A float in its shortest exact form; `null` if not finite (JSON has no NaN or infinity).
    #[inline]
    fn f64(&mut self, v: f64) {
        if v.is_finite() {
            self.out.push_str(self.ryu.format_finite(v));
        } else {
            self.out.push_str("null");
        }
    }

    #[inline]
    fn u64(&mut self, mut v: u64) {
        let mut digits = [0u8; 20];
        let mut start = digits.len();
        loop {
            start -= 1;
            digits[start] = b'0' + (v % 10) as u8;
            v /= 10;
            if v == 0 {
                break;
            }
        }
        // Only ASCII digits were written.
        self.out.push_str(std::str::from_utf8(&digits[start..]).unwrap_or("0"));
    }

    #[inline]
    fn i64(&mut self, v: i64) {
        if v < 0 {
            self.out.push('-');
        }
        self.u64(v.unsigned_abs());
    }

    /// A planar pose or velocity `(θ, x, y)`.
    #[inline]
    fn pose(&mut self, v: &[f64; 3]) {
        self.raw("{\"theta\":");
        self.f64(v[0]);
        self.raw(",\"x\":");
        self.f64(v[1]);
        self.raw(",\"y\":");
        self.f64(v[2]);
        self.raw("}");
    }

    /// A planar force `(τ, fx, fy)`.
    #[inline]
    fn wrench(&mut self, v: &[f64; 3]) {
        self.raw("{\"tau\":");
        self.f64(v[0]);
        self.raw(",\"fx\":");
        self.f64(v[1]);
        self.raw(",\"fy\":");
        self.f64(v[2]);
        self.raw("}");
    }

    /// A JSON string literal.
    fn string(&mut self, s: &str) {
        const HEX: &[u8; 16] = b"0123456789abcdef";
        self.out.push('"');
        let mut plain = 0;
        for (i, b) in s.bytes().enumerate() {
            let escape = match b {
                b'"' => "\\\"",
                b'\\' => "\\\\",
                b'\n' => "\\n",
                b'\r' => "\\r",
                b'\t' => "\\t",
                0..=0x1f => "",
                _ => continue,
            };
            // `b` is ASCII, so `i` and `i + 1` are character boundaries.
            self.out.push_str(&s[plain..i]);
            plain = i + 1;
            if escape.is_empty() {
                self.out.push_str("\\u00");
                self.out.push(HEX[usize::from(b >> 4)] as char);
                self.out.push(HEX[usize::from(b & 0xf)] as char);
            } else {
                self.out.push_str(escape);
            }
        }
        self.out.push_str(&s[plain..]);
        self.out.push('"');
    }
}

// ---------------------------------------------------------------------------------------------
// JSON Schemas. Foxglove reads `type` (a single string: "object", "array", "number", "integer",
// "string", "boolean") and `properties`/`items` to know the fields; a list of types such as
// ["number", "null"] makes it reject the schema. Floats are therefore declared "number" although
// a non-finite value is written as null; the descriptions say so.

const FLOAT_NOTE: &str = "Floats that are not finite (NaN, ±inf) are written as null.";

fn number(description: &str) -> Value {
    json!({ "type": "number", "description": description })
}

fn integer(description: &str) -> Value {
    json!({ "type": "integer", "description": description })
}

fn unsigned(description: &str) -> Value {
    json!({ "type": "integer", "minimum": 0, "description": description })
}

fn string(description: &str) -> Value {
    json!({ "type": "string", "description": description })
}

/// An object with these properties, all required, no others.
fn object(description: &str, properties: Vec<(&str, Value)>) -> Value {
    let required: Vec<Value> = properties.iter().map(|(name, _)| Value::from(*name)).collect();
    let properties: Map<String, Value> = properties.into_iter().map(|(name, v)| (name.to_owned(), v)).collect();
    json!({
        "type": "object",
        "description": description,
        "properties": properties,
        "required": required,
        "additionalProperties": false,
    })
}

/// The root of a message schema.
fn root(title: &str, description: &str, properties: Vec<(&str, Value)>) -> Value {
    let mut schema = object(&format!("{description} {FLOAT_NOTE}"), properties);
    let map = schema.as_object_mut().expect("object() builds an object");
    map.insert("$schema".into(), "https://json-schema.org/draft/2020-12/schema".into());
    map.insert("title".into(), title.into());
    schema
}

/// A planar pose `(θ, x, y)` [rad, m, m].
fn pose(description: &str) -> Value {
    object(
        &format!("{description}, world frame [rad, m, m]."),
        vec![
            ("theta", number("Orientation θ [rad].")),
            ("x", number("Position x [m].")),
            ("y", number("Position y [m].")),
        ],
    )
}

/// A planar velocity `(θ̇, ẋ, ẏ)` [rad/s, m/s, m/s].
fn velocity(description: &str) -> Value {
    object(
        &format!("{description}, world frame [rad/s, m/s, m/s]."),
        vec![
            ("theta", number("Angular velocity θ̇ [rad/s].")),
            ("x", number("Velocity ẋ [m/s].")),
            ("y", number("Velocity ẏ [m/s].")),
        ],
    )
}

/// A planar force `(τ, fx, fy)` [N m, N, N].
fn wrench(description: &str) -> Value {
    object(
        &format!("{description}, world frame [N m, N, N]."),
        vec![("tau", number("Torque τ [N m].")), ("fx", number("Force fx [N].")), ("fy", number("Force fy [N]."))],
    )
}

fn state_schema() -> Value {
    root(
        STATE_SCHEMA,
        "Robot i's sample y_k,i at tick k: its own pose, velocity and the force it exerts on the load, as the \
         plant publishes it. Log time t_k = k T; publish time published_ns (the log time in the simulator).",
        vec![
            ("tick", unsigned("Tick k this sample belongs to.")),
            ("t_s", number("Simulated time of the sample, t_k = k T [s].")),
            ("position", pose("x_i(t_k): wrist orientation and attachment position")),
            ("velocity", velocity("ẋ_i(t_k): velocity of the attachment point")),
            (
                "force_n",
                wrench(
                    "f_i(t_k⁻): force on the load as the robot's force sensor reads it (zero before the first step)",
                ),
            ),
            ("robot", unsigned("The robot (1-based).")),
            (
                "flags",
                unsigned(
                    "Status bits: 1 = safe mode (its commands are not applied), 2 = last sample of the run, \
                     4 = run stopped early.",
                ),
            ),
            ("published_ns", unsigned("CLOCK_MONOTONIC when the plant published the sample [ns]; 0 in the simulator.")),
            (
                "epoch_ns",
                unsigned(
                    "The run's epoch: CLOCK_MONOTONIC deadline of tick 0 [ns]; 0 in the simulator. A controller in \
                     wall time mode measures its time from it.",
                ),
            ),
            (
                "applied_answers",
                unsigned("The tick answered by the command the drive applies now; null: none applied yet."),
            ),
            ("law_state", law_state("The law state of that command, echoed so that a restarted controller resumes")),
            (
                "force_integral_ns",
                wrench(
                    "The force sensor's integrating channel in the wrist frame, sum over earlier samples of \
                     T R(theta_j)^T f_j [N m s, N s]: a controller back from an outage advances its integral law over \
                     the samples it missed",
                ),
            ),
            ("force_integral_world_ns", wrench("The same integral in the world frame, sum of T f_j [N m s, N s]")),
        ],
    )
}

fn command_schema() -> Value {
    root(
        COMMAND_SCHEMA,
        "Robot i's command: the applied force F_i it asks for, computed from one sample, with the controller's \
         timing. Log time t_{k+1} = (answers_tick + 1) T, the start of the step it acts on when on time; publish \
         time sent_ns (the log time in the simulator).",
        vec![
            (
                "answers_tick",
                unsigned(
                    "Tick k of the sample this command answers; on time, it is applied during [t_{k+1}, t_{k+2}).",
                ),
            ),
            ("force_n", wrench("F_i: the applied force asked for")),
            (
                "t_local_s",
                number(
                    "The controller's local time (its own clock, with offset and drift) the trajectory was evaluated \
                     at [s].",
                ),
            ),
            ("robot", unsigned("The robot (1-based).")),
            ("flags", unsigned("Status bits (reserved, zero).")),
            (
                "received_ns",
                unsigned("CLOCK_MONOTONIC when the controller woke up for this sample [ns]; 0 in the simulator."),
            ),
            ("sent_ns", unsigned("CLOCK_MONOTONIC when the controller sent this command [ns]; 0 in the simulator.")),
            (
                "wake_latency_ns",
                integer(
                    "The controller's wake-up latency for this sample [ns]: after the plant's publish in lockstep \
                     mode, after its own deadline in free mode.",
                ),
            ),
            ("allocations", unsigned("Heap allocations the controller process made since its warm-up ended.")),
            ("law_state", law_state("The law's state after this answer")),
        ],
    )
}

/// The integral force law's state as an object schema.
fn law_state(what: &str) -> Value {
    object(
        &format!(
            "{what}: the integral force law's integrator z (contact frame), gain k_f, and the sensor's integral \
             that goes with z."
        ),
        vec![
            ("z_tau", number("Integrator, torque component [N m s].")),
            ("z_x", number("Integrator, x component [N s].")),
            ("z_y", number("Integrator, y component [N s].")),
            ("kf", number("Integral gain k_f [1/s].")),
            ("integral_tau", number("The sensor's integral at the next sample, torque component [N m s].")),
            ("integral_x", number("The same, x component [N s].")),
            ("integral_y", number("The same, y component [N s].")),
        ],
    )
}

fn telemetry_schema() -> Value {
    let robot = object(
        "One robot's entry (entries are in robot order, 1-based).",
        vec![
            ("robot", unsigned("The robot (1-based).")),
            ("applied_n", wrench("Command F_i applied during [t_k, t_{k+1})")),
            ("true_force_n", wrench("True contact force f_i(t_k⁻)")),
            ("late", unsigned("Late commands of this robot so far.")),
            (
                "rejected",
                unsigned("Commands of this robot rejected so far (NaN, infinite or over the actuator limit)."),
            ),
            ("safe", json!({ "type": "boolean", "description": "The robot is in safe mode (its watchdog fired)." })),
            ("applied_answers", unsigned("The tick the applied command answered; null: no command applied yet.")),
        ],
    );
    root(
        TELEMETRY_SCHEMA,
        "The plant's ground truth and timing at tick k, for observers. Log time t_k; publish time published_ns \
         (the log time in the simulator).",
        vec![
            ("tick", unsigned("Tick k.")),
            ("t_s", number("Simulated time t_k = k T [s].")),
            ("flags", unsigned("Run flags: 2 = last tick of the run, 4 = run stopped early.")),
            ("pose", pose("x_c(t_k): load pose")),
            ("velocity", velocity("ẋ_c(t_k): load velocity")),
            ("deadline_ns", unsigned("CLOCK_MONOTONIC deadline of tick k [ns].")),
            ("wake_latency_ns", integer("Wake-up latency of tick k, actual − scheduled [ns].")),
            ("commands_taken_ns", unsigned("CLOCK_MONOTONIC when the plant took the commands at tick k [ns].")),
            ("published_ns", unsigned("CLOCK_MONOTONIC when the samples of tick k were published [ns].")),
            ("previous_compute_ns", unsigned("Compute time of tick k − 1, wake to end of its step [ns].")),
            ("overruns", unsigned("Ticks so far that started after the next deadline had passed.")),
            ("allocations", unsigned("Heap allocations the plant process made since its warm-up ended.")),
            (
                "robots",
                json!({
                    "type": "array",
                    "description": "Per-robot truth, one entry per robot of the run.",
                    "items": robot,
                }),
            ),
        ],
    )
}

fn event_schema() -> Value {
    root(
        EVENT_SCHEMA,
        "An event of the run (start, stop, late command, safe mode, overrun, …). Log time t_s.",
        vec![
            ("tick", unsigned("The tick the event happened at.")),
            ("t_s", number("Simulated time of the event [s].")),
            ("kind", string("Short machine-readable kind, e.g. start, late, safe_mode, overrun, stop.")),
            ("robot", unsigned("The robot (1-based) the event is about; null: the whole run.")),
            ("text", string("Human-readable description.")),
        ],
    )
}

/// Makes a recording whose writer was killed readable again: an MCAP file without its summary
/// section (the recorder died before `finish`) has its complete chunks read back, in order, and
/// rewritten as a complete file. A complete file is left alone. Returns the messages kept.
pub fn repair(path: &Path) -> Result<u64, McapLogError> {
    let bytes = std::fs::read(path).map_err(|source| McapLogError::Create { path: path.to_path_buf(), source })?;
    let mcap_err = |context: &str, source: McapError| McapLogError::Mcap {
        path: path.to_path_buf(),
        context: context.into(),
        source,
    };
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
    let file = File::create(&tmp).map_err(|source| McapLogError::Create { path: tmp.clone(), source })?;
    let mut w = WriteOptions::new()
        .compression(Some(Compression::Lz4))
        .profile("cotransport")
        .create(BufWriter::new(file))
        .map_err(|e| mcap_err("creating the repaired file", e))?;
    for m in &messages {
        w.write(m).map_err(|e| mcap_err("rewriting a message", e))?;
    }
    w.finish().map_err(|e| mcap_err("finishing the repaired file", e))?;
    drop(w);
    std::fs::rename(&tmp, path).map_err(|source| McapLogError::Flush { path: path.to_path_buf(), source })?;
    Ok(messages.len() as u64)
}

/// The robots' messages of one or more recordings, read back exactly (floats in their shortest
/// exact form read back to the same bits; `null` as NaN): per robot (0-based), its samples and
/// the commands its controller sent, each sorted by tick, as `cotransport replay` feeds them
/// to a law.
#[derive(Clone, Debug, Default)]
pub struct RobotMessages {
    /// Robot `i`'s samples, by tick (one per tick; a tick recorded twice keeps the first).
    pub states: Vec<Vec<RobotSample>>,
    /// Robot `i`'s controller's commands in the order they answer (one per answered tick).
    pub commands: Vec<Vec<RobotCommand>>,
}

/// Reads the robots' states and commands of the MCAP files `paths` (a run's recording, and
/// those of its restarted recorders), for `robots` robots.
pub fn read_robot_messages(paths: &[PathBuf], robots: usize) -> Result<RobotMessages, McapLogError> {
    let mut out = RobotMessages { states: vec![Vec::new(); robots], commands: vec![Vec::new(); robots] };
    for path in paths {
        let bytes = std::fs::read(path).map_err(|source| McapLogError::Create { path: path.clone(), source })?;
        let stream = mcap::MessageStream::new(&bytes).map_err(|source| McapLogError::Mcap {
            path: path.clone(),
            context: "reading the recording".into(),
            source,
        })?;
        for m in stream {
            let m = m.map_err(|source| McapLogError::Mcap {
                path: path.clone(),
                context: "reading a message".into(),
                source,
            })?;
            let topic = m.channel.topic.as_str();
            let (is_state, is_command) = (topic.ends_with("/state"), topic.ends_with("/command"));
            if !(is_state || is_command) {
                continue;
            }
            let what = if is_state { "RobotSample" } else { "RobotCommand" };
            let bad = || McapLogError::BadMessage { path: path.clone(), topic: topic.to_string(), what };
            let v: Value = serde_json::from_slice(&m.data).map_err(|_| bad())?;
            let robot = v["robot"].as_u64().filter(|&r| r >= 1 && r as usize <= robots).ok_or_else(bad)?;
            let i = robot as usize - 1;
            if is_state {
                out.states[i].push(sample_from_json(&v).ok_or_else(bad)?);
            } else {
                out.commands[i].push(command_from_json(&v).ok_or_else(bad)?);
            }
        }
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

fn num(v: &Value) -> Option<f64> {
    if v.is_null() {
        Some(f64::NAN)
    } else {
        v.as_f64()
    }
}

fn triple(v: &Value) -> Option<[f64; 3]> {
    // A pose `{theta, x, y}` or a wrench `{tau, fx, fy}` (see `Json::pose`, `Json::wrench`).
    if v.get("theta").is_some() {
        Some([num(&v["theta"])?, num(&v["x"])?, num(&v["y"])?])
    } else {
        Some([num(&v["tau"])?, num(&v["fx"])?, num(&v["fy"])?])
    }
}

fn law_state_from_json(v: &Value) -> Option<[f64; LAW_STATE_LEN]> {
    let mut a = [0.0; LAW_STATE_LEN];
    for (i, key) in LAW_STATE_KEYS.iter().enumerate() {
        a[i] = num(&v[*key])?;
    }
    Some(a)
}

fn sample_from_json(v: &Value) -> Option<RobotSample> {
    Some(RobotSample {
        tick: v["tick"].as_u64()?,
        t_s: num(&v["t_s"])?,
        position: triple(&v["position"])?,
        velocity: triple(&v["velocity"])?,
        force_n: triple(&v["force_n"])?,
        robot: v["robot"].as_u64()? as u32,
        flags: v["flags"].as_u64()? as u32,
        published_ns: v["published_ns"].as_u64()?,
        epoch_ns: v["epoch_ns"].as_u64()?,
        applied_answers: if v["applied_answers"].is_null() { u64::MAX } else { v["applied_answers"].as_u64()? },
        law_state: law_state_from_json(&v["law_state"])?,
        force_integral_ns: triple(&v["force_integral_ns"])?,
        force_integral_world_ns: triple(&v["force_integral_world_ns"])?,
    })
}

fn command_from_json(v: &Value) -> Option<RobotCommand> {
    Some(RobotCommand {
        answers_tick: v["answers_tick"].as_u64()?,
        force_n: triple(&v["force_n"])?,
        t_local_s: num(&v["t_local_s"])?,
        robot: v["robot"].as_u64()? as u32,
        flags: v["flags"].as_u64()? as u32,
        received_ns: v["received_ns"].as_u64()?,
        sent_ns: v["sent_ns"].as_u64()?,
        wake_latency_ns: v["wake_latency_ns"].as_i64()?,
        allocations: v["allocations"].as_u64()?,
        law_state: law_state_from_json(&v["law_state"])?,
    })
}

/// The simulator's recording: every robot's sample and every command its controller sent,
/// tick by tick, in the real-time recorder's MCAP layout (`recording.mcap` of a `cotransport
/// sim` run), so that a simulated run is replayed as a real-time one is. The first write
/// error is kept and returned by [`SimRecording::finish`].
pub struct SimRecording {
    log: McapLog,
    period_s: f64,
    error: Option<McapLogError>,
}

impl SimRecording {
    /// A recording at `path` of `scenario`'s robots.
    pub fn create(path: &Path, scenario: &Scenario) -> Result<Self, McapLogError> {
        let robots = scenario.robots.len().to_string();
        let meta = [("scenario", scenario.name.as_str()), ("mode", "sim"), ("robots", robots.as_str())];
        Ok(Self { log: McapLog::create(path, scenario.robots.len(), &meta)?, period_s: scenario.period_s, error: None })
    }

    /// Closes the file; the first error of the run, if any.
    pub fn finish(self) -> Result<(), McapLogError> {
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
        let period_s = self.period_s;
        let mut write = || -> Result<(), McapLogError> {
            for s in view.samples {
                self.log.state(s, period_s)?;
            }
            for c in view.sent.iter().flatten() {
                self.log.command(c, period_s)?;
            }
            Ok(())
        };
        if let Err(e) = write() {
            self.error = Some(e);
        }
    }
}
