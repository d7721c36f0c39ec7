//! The recorder's MCAP file read back as its users read it: by the Rust `mcap` crate and by the
//! Python `mcap` reader (`pip install mcap`), with every field checked against its JSON Schema.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

use cotransport_record::mcap::{McapLog, McapLogError};
use cotransport_runtime::{PlantTelemetry, RobotCommand, RobotSample};
use serde_json::Value;

const PERIOD_S: f64 = 0.001;
const PERIOD_NS: u64 = 1_000_000;
const TICKS: u64 = 3;
const ROBOTS: usize = 2;
/// The event text: quotes, backslash, control characters and non-ASCII must survive.
const EVENT_TEXT: &str = "run \"demo\" started\n\tpath C:\\runs, bell \u{7}, θ = 0.5 rad ✓";

const METADATA: &[(&str, &str)] = &[
    ("scenario", "paper-trapezoid"),
    ("domain", "7"),
    ("mode", "lockstep"),
    ("scenario_toml", "name = \"paper-trapezoid\"\n[gains]\nkp = 200.0\n"),
];

fn sample(tick: u64, robot: u32) -> RobotSample {
    let r = f64::from(robot);
    let k = tick as f64;
    RobotSample {
        tick,
        t_s: k * PERIOD_S,
        position: [0.25 * r, k + 0.5, -1.25 * r],
        // Robot 2's velocity at tick 1 is NaN: it must come out as null.
        velocity: [0.125, if robot == 2 && tick == 1 { f64::NAN } else { 0.5 * k }, -2.0],
        force_n: [10.0 * r + k, -3.5 * r, 100.0 * k + r],
        robot,
        flags: if tick + 1 == TICKS { RobotSample::FLAG_LAST } else { 0 },
        // Robot 1 runs "in the simulator" (no stamp), robot 2 has monotonic stamps.
        published_ns: if robot == 2 { 5_000_000_000 + tick * 1_000 } else { 0 },
        // Later fields (the run's epoch) are zero, as in the simulator.
        ..Default::default()
    }
}

fn command(answers: u64, robot: u32) -> RobotCommand {
    RobotCommand {
        answers_tick: answers,
        force_n: [-(answers as f64) - 0.5, 20.0 * f64::from(robot), 0.75],
        // An infinite local time must come out as null too.
        t_local_s: if robot == 1 && answers == 2 { f64::INFINITY } else { answers as f64 * PERIOD_S + 0.5 },
        robot,
        flags: 0,
        received_ns: if robot == 2 { 5_000_000_500 + answers * 1_000 } else { 0 },
        sent_ns: if robot == 2 { 5_000_000_700 + answers * 1_000 } else { 0 },
        wake_latency_ns: -42,
        allocations: 0,
        law_state: [0.0; cotransport_runtime::LAW_STATE_LEN],
    }
}

fn telemetry(tick: u64) -> PlantTelemetry {
    let mut t = PlantTelemetry {
        tick,
        t_s: tick as f64 * PERIOD_S,
        robots: ROBOTS as u32,
        pose: [0.0625, tick as f64, 2.5],
        velocity: [0.0, 1.5, -0.5],
        deadline_ns: 7_000_000_000 + tick * PERIOD_NS,
        wake_latency_ns: 1_234,
        commands_taken_ns: 7_000_001_000 + tick * PERIOD_NS,
        published_ns: 7_000_002_000 + tick * PERIOD_NS,
        previous_compute_ns: 15_000,
        overruns: tick,
        allocations: 0,
        ..Default::default()
    };
    for i in 0..ROBOTS {
        let r = i as f64 + 1.0;
        t.applied_n[i] = [r, 2.0 * r + tick as f64, -r];
        t.true_force_n[i] = [-r, 0.5, r * 4.0];
        t.late[i] = i as u32;
        if tick > 0 {
            t.applied_answers[i] = tick - 1;
        }
    }
    // Beyond `robots` the arrays hold junk that must not be written.
    t.applied_n[ROBOTS] = [999.0; 3];
    t
}

/// Writes the test file: per tick, each robot's sample, the telemetry, each robot's command;
/// two events. Returns the message count the log reports.
fn write_test_file(path: &Path) -> u64 {
    let mut log = McapLog::create(path, ROBOTS, METADATA).unwrap();
    log.event(0, 0.0, "start", None, EVENT_TEXT).unwrap();
    for k in 0..TICKS {
        for r in 1..=ROBOTS as u32 {
            log.state(&sample(k, r), PERIOD_S).unwrap();
        }
        log.telemetry(&telemetry(k)).unwrap();
        for r in 1..=ROBOTS as u32 {
            log.command(&command(k, r), PERIOD_S).unwrap();
        }
    }
    log.event(2, 2.0 * PERIOD_S, "late", Some(2), "robot 2 late").unwrap();
    let n = log.messages();
    log.finish().unwrap();
    n
}

const STATES: u64 = TICKS * ROBOTS as u64;
const COMMANDS: u64 = TICKS * ROBOTS as u64;
const MESSAGES: u64 = STATES + COMMANDS + TICKS + 2;

fn topics() -> BTreeMap<String, &'static str> {
    let mut t = BTreeMap::new();
    for i in 1..=ROBOTS {
        t.insert(format!("/robot/{i}/state"), "cotransport.RobotSample");
        t.insert(format!("/robot/{i}/command"), "cotransport.RobotCommand");
    }
    t.insert("/plant/telemetry".into(), "cotransport.PlantTelemetry");
    t.insert("/events".into(), "cotransport.Event");
    t
}

/// One message as read back.
struct Read {
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    json: Value,
}

fn planar(v: &Value, names: [&str; 3]) -> [Option<f64>; 3] {
    let obj = v.as_object().unwrap_or_else(|| panic!("not an object: {v}"));
    assert_eq!(obj.len(), 3, "{v}");
    names.map(|n| obj.get(n).unwrap_or_else(|| panic!("no {n} in {v}")).as_f64())
}

fn pose(v: &Value) -> [Option<f64>; 3] {
    planar(v, ["theta", "x", "y"])
}

fn wrench(v: &Value) -> [Option<f64>; 3] {
    planar(v, ["tau", "fx", "fy"])
}

fn some(v: [f64; 3]) -> [Option<f64>; 3] {
    v.map(Some)
}

/// `value` has exactly the properties `schema` declares, recursively, with the declared types
/// (a number or integer may be null: non-finite floats and "none" markers).
fn conforms(value: &Value, schema: &Value, at: &str) {
    let ty = schema["type"].as_str().unwrap_or_else(|| panic!("{at}: `type` must be one string for Foxglove"));
    match (ty, value) {
        ("object", Value::Object(map)) => {
            let props = schema["properties"].as_object().unwrap_or_else(|| panic!("{at}: object without properties"));
            let declared: BTreeSet<&String> = props.keys().collect();
            let present: BTreeSet<&String> = map.keys().collect();
            assert_eq!(present, declared, "{at}: fields differ from the schema");
            let required: BTreeSet<&str> =
                schema["required"].as_array().unwrap().iter().map(|r| r.as_str().unwrap()).collect();
            assert_eq!(required, declared.iter().map(|s| s.as_str()).collect(), "{at}: all fields are required");
            for (k, v) in map {
                let sub = &props[k];
                assert!(sub["description"].as_str().is_some_and(|d| !d.is_empty()), "{at}.{k} has no description");
                conforms(v, sub, &format!("{at}.{k}"));
            }
        }
        ("array", Value::Array(items)) => {
            for (i, v) in items.iter().enumerate() {
                conforms(v, &schema["items"], &format!("{at}[{i}]"));
            }
        }
        ("number", Value::Number(_))
        | ("number" | "integer", Value::Null)
        | ("string", Value::String(_))
        | ("boolean", Value::Bool(_)) => {}
        ("integer", Value::Number(n)) => {
            assert!(n.is_u64() || n.is_i64(), "{at}: {n} is not an integer");
            if schema["minimum"] == 0 {
                assert!(n.is_u64(), "{at}: {n} is negative");
            }
        }
        _ => panic!("{at}: {value} is not of type {ty}"),
    }
}

#[test]
fn file_reads_back_with_the_rust_mcap_crate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    assert_eq!(write_test_file(&path), MESSAGES);
    let bytes = std::fs::read(&path).unwrap();

    // Summary: statistics, channels, schemas, chunk and metadata indexes.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("the file has a summary");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, MESSAGES);
    assert_eq!(stats.channel_count as usize, 2 * ROBOTS + 2);
    assert_eq!(stats.schema_count, 4);
    assert_eq!(stats.metadata_count, 1);
    assert!(stats.chunk_count >= 1);
    assert!(summary.chunk_indexes.iter().all(|c| c.compression == "lz4"), "{:?}", summary.chunk_indexes);
    let expected = topics();
    let mut schemas = BTreeMap::new();
    let mut seen = BTreeMap::new();
    for ch in summary.channels.values() {
        assert_eq!(ch.message_encoding, "json", "{}", ch.topic);
        let schema = ch.schema.as_ref().unwrap_or_else(|| panic!("{} has no schema", ch.topic));
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(Some(&schema.name.as_str()), expected.get(&ch.topic), "{}", ch.topic);
        let json: Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(json["type"], "object");
        assert_eq!(json["title"], schema.name.as_str());
        let robot = ch.topic.strip_prefix("/robot/").and_then(|t| t.split('/').next());
        assert_eq!(ch.metadata.get("robot").map(String::as_str), robot, "{} channel metadata", ch.topic);
        schemas.insert(ch.topic.clone(), json);
        seen.insert(ch.topic.clone(), schema.name.as_str());
    }
    assert_eq!(seen, expected);

    // Metadata.
    assert_eq!(summary.metadata_indexes.len(), 1);
    assert_eq!(summary.metadata_indexes[0].name, "cotransport");
    let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
    let want: BTreeMap<String, String> = METADATA.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    assert_eq!(meta.metadata, want);

    // Every message.
    let mut by_topic: BTreeMap<String, Vec<Read>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let json: Value = serde_json::from_slice(&m.data).unwrap_or_else(|e| {
            panic!("{}: invalid JSON ({e}): {}", m.channel.topic, String::from_utf8_lossy(&m.data))
        });
        conforms(&json, &schemas[&m.channel.topic], &m.channel.topic);
        by_topic.entry(m.channel.topic.clone()).or_default().push(Read {
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            json,
        });
    }
    let counts: BTreeMap<&str, usize> = by_topic.iter().map(|(t, v)| (t.as_str(), v.len())).collect();
    let want_counts: BTreeMap<&str, usize> = [
        ("/robot/1/state", 3),
        ("/robot/2/state", 3),
        ("/robot/1/command", 3),
        ("/robot/2/command", 3),
        ("/plant/telemetry", 3),
        ("/events", 2),
    ]
    .into();
    assert_eq!(counts, want_counts);
    for (topic, msgs) in &by_topic {
        let seq: Vec<u32> = msgs.iter().map(|m| m.sequence).collect();
        assert_eq!(seq, (0..msgs.len() as u32).collect::<Vec<_>>(), "{topic}: per-channel sequence numbers");
    }

    // States: log time k T, publish time the plant's stamp (or the log time), values.
    for r in 1..=ROBOTS as u32 {
        for (k, m) in by_topic[&format!("/robot/{r}/state")].iter().enumerate() {
            let k = k as u64;
            let s = sample(k, r);
            let v = &m.json;
            assert_eq!(m.log_time, k * PERIOD_NS);
            assert_eq!(m.publish_time, if r == 2 { s.published_ns } else { m.log_time });
            assert_eq!(v["tick"], k);
            assert_eq!(v["robot"], r);
            assert_eq!(v["t_s"].as_f64(), Some(s.t_s));
            assert_eq!(v["flags"], s.flags);
            assert_eq!(v["published_ns"], s.published_ns);
            assert_eq!(v["epoch_ns"], s.epoch_ns);
            assert_eq!(pose(&v["position"]), some(s.position));
            assert_eq!(wrench(&v["force_n"]), some(s.force_n));
            if r == 2 && k == 1 {
                assert!(v["velocity"]["x"].is_null(), "NaN must be null: {v}");
                assert_eq!(v["velocity"]["theta"].as_f64(), Some(0.125));
            } else {
                assert_eq!(pose(&v["velocity"]), some(s.velocity));
            }
        }
    }

    // Commands: log time (answers + 1) T, publish time sent_ns (or the log time).
    for r in 1..=ROBOTS as u32 {
        for (k, m) in by_topic[&format!("/robot/{r}/command")].iter().enumerate() {
            let k = k as u64;
            let c = command(k, r);
            let v = &m.json;
            assert_eq!(m.log_time, (k + 1) * PERIOD_NS);
            assert_eq!(m.publish_time, if r == 2 { c.sent_ns } else { m.log_time });
            assert_eq!(v["answers_tick"], k);
            assert_eq!(v["robot"], r);
            assert_eq!(wrench(&v["force_n"]), some(c.force_n));
            assert_eq!(v["wake_latency_ns"], -42);
            assert_eq!(v["received_ns"], c.received_ns);
            assert_eq!(v["sent_ns"], c.sent_ns);
            if r == 1 && k == 2 {
                assert!(v["t_local_s"].is_null(), "infinity must be null: {v}");
            } else {
                assert_eq!(v["t_local_s"].as_f64(), Some(c.t_local_s));
            }
        }
    }

    // Telemetry: only the first `robots` entries; "no command yet" is null.
    for (k, m) in by_topic["/plant/telemetry"].iter().enumerate() {
        let k = k as u64;
        let t = telemetry(k);
        let v = &m.json;
        assert_eq!(m.log_time, k * PERIOD_NS, "the same log time as the tick's samples");
        assert_eq!(m.publish_time, t.published_ns);
        assert_eq!(v["tick"], k);
        assert_eq!(pose(&v["pose"]), some(t.pose));
        assert_eq!(pose(&v["velocity"]), some(t.velocity));
        assert_eq!(v["deadline_ns"], t.deadline_ns);
        assert_eq!(v["overruns"], k);
        let robots = v["robots"].as_array().unwrap();
        assert_eq!(robots.len(), ROBOTS, "only t.robots entries: {v}");
        for (i, e) in robots.iter().enumerate() {
            assert_eq!(e["robot"], i + 1);
            assert_eq!(wrench(&e["applied_n"]), some(t.applied_n[i]));
            assert_eq!(wrench(&e["true_force_n"]), some(t.true_force_n[i]));
            assert_eq!(e["late"], i);
            if k == 0 {
                assert!(e["applied_answers"].is_null(), "u64::MAX is null: {e}");
            } else {
                assert_eq!(e["applied_answers"], k - 1);
            }
        }
    }

    // Events: strings escaped and read back intact.
    let events = &by_topic["/events"];
    assert_eq!(events[0].json["kind"], "start");
    assert_eq!(events[0].json["text"], EVENT_TEXT);
    assert!(events[0].json["robot"].is_null());
    assert_eq!(events[0].log_time, 0);
    assert_eq!(events[1].json["kind"], "late");
    assert_eq!(events[1].json["robot"], 2);
    assert_eq!(events[1].json["tick"], 2);
    assert_eq!(events[1].log_time, 2 * PERIOD_NS);
    assert_eq!(events[1].publish_time, events[1].log_time);
}

#[test]
fn bad_messages_are_refused_and_the_file_stays_valid() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-dir").join("run.mcap");
    let e = McapLog::create(&missing, 1, &[]).err().expect("no directory");
    assert!(matches!(e, McapLogError::Create { .. }) && e.to_string().contains("no-such-dir"), "{e}");

    let path = dir.path().join("bad.mcap");
    let mut log = McapLog::create(&path, ROBOTS, &[]).unwrap();
    for robot in [0, 3] {
        let e = log.state(&sample(0, robot), PERIOD_S).unwrap_err();
        assert!(matches!(e, McapLogError::UnknownRobot { robot: r, robots: 2, .. } if r == robot), "{e}");
        let e = log.command(&command(0, robot), PERIOD_S).unwrap_err();
        assert!(e.to_string().contains(&format!("robot {robot} has no command channel")), "{e}");
    }
    for period in [0.0, -PERIOD_S, f64::NAN] {
        let e = log.state(&sample(0, 1), period).unwrap_err();
        assert!(matches!(e, McapLogError::InvalidPeriod { .. }), "{e}");
    }
    let mut t = telemetry(0);
    t.robots = 129;
    let e = log.telemetry(&t).unwrap_err();
    assert!(matches!(e, McapLogError::TooManyRobots { robots: 129, max: 128, .. }), "{e}");
    assert_eq!(log.messages(), 0);

    // Enough messages for several chunks; all read back in order.
    let n = 30_000u64;
    for k in 0..n {
        log.state(&sample(k, 1 + (k % 2) as u32), PERIOD_S).unwrap();
    }
    assert_eq!(log.messages(), n);
    log.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(summary.chunk_indexes.len() >= 2, "{} chunks", summary.chunk_indexes.len());
    let mut count = 0u64;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        assert_eq!(v["tick"], count);
        assert_eq!(m.log_time, count * PERIOD_NS);
        count += 1;
    }
    assert_eq!(count, n);
}

/// Reads the file with the Python `mcap` package and prints what it found as JSON.
const PYTHON_READER: &str = r#"
import collections, json, sys
from mcap.reader import make_reader

counts = collections.Counter()
nulls = 0
encodings = set()
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        msg = json.loads(message.data)
        counts[channel.topic] += 1
        encodings.add((channel.message_encoding, schema.encoding, schema.name))
        json.loads(schema.data)
        if channel.topic == "/robot/2/state" and msg["tick"] == 1 and msg["velocity"]["x"] is None:
            nulls += 1
        if channel.topic == "/events" and msg["kind"] == "start":
            text = msg["text"]
    metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    summary = reader.get_summary()
print(json.dumps({
    "counts": counts,
    "nan_as_null": nulls,
    "encodings": sorted(map(list, encodings)),
    "metadata": metadata,
    "message_count": summary.statistics.message_count,
    "compression": sorted({c.compression for c in summary.chunk_indexes}),
    "text": text,
}, sort_keys=True))
"#;

#[test]
fn file_reads_back_with_the_python_mcap_reader() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_test_file(&path);
    let out = match Command::new("python3").arg("-c").arg(PYTHON_READER).arg(&path).output() {
        Ok(out) => out,
        Err(e) => panic!("cannot run python3 ({e}): install Python 3, then run `pip install mcap`"),
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    if stderr.contains("ModuleNotFoundError") || stderr.contains("No module named") {
        panic!("the Python `mcap` reader is missing: run `pip install mcap` (it brings lz4 too)\n{stderr}");
    }
    assert!(out.status.success(), "the Python mcap reader failed on the file:\n{stderr}");
    let report: Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}\n{stderr}", String::from_utf8_lossy(&out.stdout)));
    let counts: BTreeMap<String, u64> = serde_json::from_value(report["counts"].clone()).unwrap();
    let want: BTreeMap<String, u64> = [
        ("/robot/1/state", 3),
        ("/robot/2/state", 3),
        ("/robot/1/command", 3),
        ("/robot/2/command", 3),
        ("/plant/telemetry", 3),
        ("/events", 2),
    ]
    .into_iter()
    .map(|(t, n)| (t.to_string(), n))
    .collect();
    assert_eq!(counts, want, "{report}");
    assert_eq!(report["message_count"], MESSAGES);
    assert_eq!(report["nan_as_null"], 1, "{report}");
    assert_eq!(report["compression"], serde_json::json!(["lz4"]));
    assert_eq!(report["text"], EVENT_TEXT);
    let encodings: Vec<(String, String, String)> = serde_json::from_value(report["encodings"].clone()).unwrap();
    assert_eq!(encodings.len(), 4, "{encodings:?}");
    assert!(encodings.iter().all(|(m, s, _)| m == "json" && s == "jsonschema"), "{encodings:?}");
    let meta = &report["metadata"]["cotransport"];
    for (k, v) in METADATA {
        assert_eq!(meta[*k], *v, "metadata {k}: {report}");
    }
}
