#!/usr/bin/env python3
"""The judge of a recording: reads a run directory's ROS 2 bag with readers no one on the
project wrote, and checks it against itself and against the run's load.csv.

    check_bag.py RUN_DIR [--expect-robots N]
    check_bag.py --self-test

RUN_DIR is a rosbag2 (Jazzy) bag directory: metadata.yaml and the bag's MCAP files
(recording.mcap, recording.2.mcap, ...), beside the run's load.csv. The checks:

(a) rosbags opens the bag (rosbags.highlevel.AnyReader over the directory, which registers the
    message types from the bag's own embedded definitions only, no prebuilt types) and decodes
    every message of every connection; the topics below must be there with their types
    (extra topics are fine; with --expect-robots N, the per-robot topics of robots 1..N);
(b) every transform of every /tf message whose child frame is `load` (`load_desired`) matches
    the load.csv row of its tick (stamp / T, rounded; T is metadata.yaml's custom_data
    period_s, else 0.001 s): translation x and y exactly equal to x, y (theta_des, x_des,
    y_des), z exactly 0, rotation (0, 0, sin(theta/2), cos(theta/2)) to 1e-12;
(c) every .mcap file in RUN_DIR, read on its own with the `mcap` reader and decoded with
    `mcap-ros2-support` from the file's schemas, gives the same count per topic as rosbags;
(d) metadata.yaml's per-topic counts, total, file list (== the .mcap files present, in
    relative_file_paths and files alike), per-file counts and times agree with what was decoded.
(e) every topic has a RIHS01 type_description_hash (rosbags checks it against the embedded
    definition), and a standard type's is ROS 2 Jazzy's own;
(f) a run without ground truth (metadata.yaml's custom_data ground_truth "false": hardware,
    not a simulation) says so everywhere: the `cotransport.plant` metadata records agree with
    custom_data (every file its recorder closed has one; a repaired part, none), every
    /plant/telemetry message has the no-ground-truth flag (256) and a NaN load pose (a run with
    ground truth: neither), /load/pose and /tf_static have no message, /tf no `load` frame and
    one `grasp_<i>` frame per robot in each message (with --expect-robots; the load's checks of
    (b) then cover `load_desired` only);

Prints one JSON object on its last line and exits 0:
    {"messages": total, "topics": {topic: count}, "tf_load_checked": n,
     "tf_desired_checked": n, "max_rotation_error": x, "ground_truth": bool,
     "telemetry_checked": n}
On any failure prints each (what and where) to stderr and exits 1.

--self-test builds small bags with rosbags' own Writer (rosbags' Jazzy types for the standard
messages, stand-in definitions for cotransport_msgs) in a temporary directory, checks that a
good one passes and that broken ones fail for the right reason. Needs the packages of
requirements.txt beside this file (./scripts/test installs them).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import sys
import tempfile
from collections import Counter
from pathlib import Path

try:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_typestore
    from ruamel.yaml import YAML
except ImportError as exc:  # pragma: no cover - depends on the machine
    sys.exit(
        f'check_bag.py: {exc}; install tests/python/requirements.txt '
        '(./scripts/test does: python3 -m pip install -r tests/python/requirements.txt)'
    )

TF = 'tf2_msgs/msg/TFMessage'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
# Topics every recording has, with their types.
COMMON_TOPICS = {
    '/plant/telemetry': 'cotransport_msgs/msg/PlantTelemetry',
    '/events': 'cotransport_msgs/msg/Event',
    '/tf': TF,
    '/tf_static': TF,
    '/scene': 'visualization_msgs/msg/MarkerArray',
    '/load/pose': POSE_STAMPED,
    '/load/desired': POSE_STAMPED,
}
# Topics of robot i, `/robot/<i>/<suffix>`.
ROBOT_TOPICS = {
    'state': 'cotransport_msgs/msg/RobotState',
    'command': 'cotransport_msgs/msg/RobotCommand',
    'wrench': 'geometry_msgs/msg/WrenchStamped',
}
# Required topics that may hold no message in a short run (events happen as they happen).
MAY_BE_EMPTY = {'/events'}
DEFAULT_PERIOD_S = 0.001
# ROS 2 Jazzy's standard types, as rosbags ships them: a standard type's hash must be theirs.
JAZZY = get_typestore(Stores.ROS2_JAZZY)
ROTATION_TOLERANCE = 1e-12
# Child frames of /tf checked against load.csv, with the columns of their pose.
TF_FRAMES = {'load': ('theta', 'x', 'y'), 'load_desired': ('theta_des', 'x_des', 'y_des')}
METADATA_FILE = 'metadata.yaml'
# (f): the MCAP metadata record that says whether the plant had ground truth, and the
# telemetry's flag when it had none.
PLANT_RECORD = 'cotransport.plant'
FLAG_NO_GROUND_TRUTH = 256
TELEMETRY = '/plant/telemetry'
# Failures printed per kind before the rest are only counted.
SHOWN_PER_KIND = 20


class Failures:
    """The failures found, by kind, each with what and where."""

    def __init__(self) -> None:
        self.items: list[tuple[str, str]] = []
        self.per_kind: Counter[str] = Counter()

    def add(self, kind: str, text: str) -> None:
        self.per_kind[kind] += 1
        self.items.append((kind, text))

    def __bool__(self) -> bool:
        return bool(self.items)

    def kinds(self) -> set[str]:
        return set(self.per_kind)

    def report(self, out=sys.stderr) -> None:
        shown: Counter[str] = Counter()
        for kind, text in self.items:
            shown[kind] += 1
            if shown[kind] <= SHOWN_PER_KIND:
                print(f'FAIL [{kind}] {text}', file=out)
        for kind, n in sorted(self.per_kind.items()):
            if n > SHOWN_PER_KIND:
                print(f'FAIL [{kind}] ... and {n - SHOWN_PER_KIND} more like these', file=out)
        print(f'check_bag: {len(self.items)} failure(s)', file=out)


def warn(text: str) -> None:
    """A finding that does not fail the check."""
    print(f'WARN {text}', file=sys.stderr)


def required_topics(expect_robots: int | None) -> dict[str, str]:
    """The topics the bag must have, with their types."""
    topics = dict(COMMON_TOPICS)
    for i in range(1, (expect_robots or 0) + 1):
        for suffix, typ in ROBOT_TOPICS.items():
            topics[f'/robot/{i}/{suffix}'] = typ
    return topics


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def same(a: float, b: float) -> bool:
    """Exactly equal (a NaN equals a NaN: both sides say the same)."""
    return a == b or (math.isnan(a) and math.isnan(b))


def load_metadata(run_dir: Path, failures: Failures) -> dict | None:
    path = run_dir / METADATA_FILE
    try:
        with path.open(encoding='utf-8') as f:
            doc = YAML(typ='safe').load(f)
        info = doc['rosbag2_bagfile_information']
        if not isinstance(info, dict):
            raise TypeError('rosbag2_bagfile_information is not a mapping')
        return info
    except Exception as exc:  # noqa: BLE001 - any reason is a failure to report
        failures.add('metadata', f'{path}: cannot read: {type(exc).__name__}: {exc}')
        return None


def period_of(info: dict | None, failures: Failures) -> float:
    custom = (info or {}).get('custom_data') or {}
    if not isinstance(custom, dict) or 'period_s' not in custom:
        return DEFAULT_PERIOD_S
    try:
        period = float(custom['period_s'])
    except (TypeError, ValueError):
        failures.add('metadata', f'custom_data.period_s {custom["period_s"]!r} is not a number')
        return DEFAULT_PERIOD_S
    if not (period > 0 and math.isfinite(period)):
        failures.add('metadata', f'custom_data.period_s {period!r} is not a positive period')
        return DEFAULT_PERIOD_S
    return period


def ground_truth_of(info: dict | None) -> bool | None:
    """custom_data's ground_truth (None: the bag does not say, as before it was recorded)."""
    custom = (info or {}).get('custom_data') or {}
    value = custom.get('ground_truth') if isinstance(custom, dict) else None
    return None if value is None else str(value) == 'true'


class TruthCheck:
    """(f) on the telemetry: its flag and its load pose agree with the bag's ground truth."""

    def __init__(self, truth: bool | None, failures: Failures) -> None:
        self.truth = truth
        self.failures = failures
        self.checked = 0

    def telemetry(self, msg, log_time: int) -> None:
        flags, pose = getattr(msg, 'flags', None), getattr(msg, 'pose', None)
        if self.truth is None or flags is None or pose is None:
            return
        unknown = bool(int(flags) & FLAG_NO_GROUND_TRUTH)
        nan = all(math.isnan(float(v)) for v in pose)
        if unknown == self.truth or nan == self.truth:
            self.failures.add(
                'truth',
                f'{TELEMETRY} at log time {log_time} ns: flags {int(flags)}, pose {list(pose)}, but '
                f'custom_data ground_truth is {str(self.truth).lower()}',
            )
        self.checked += 1


def load_rows(run_dir: Path, failures: Failures) -> dict[int, dict[str, float]] | None:
    """load.csv's rows by tick (the pose columns only)."""
    path = run_dir / 'load.csv'
    columns = sorted({c for cols in TF_FRAMES.values() for c in cols})
    rows: dict[int, dict[str, float]] = {}
    try:
        with path.open(newline='', encoding='utf-8') as f:
            reader = csv.DictReader(f)
            missing = [c for c in ['tick', *columns] if c not in (reader.fieldnames or [])]
            if missing:
                failures.add('load.csv', f'{path}: no column {", ".join(missing)} (header {reader.fieldnames})')
                return None
            for line, row in enumerate(reader, start=2):
                try:
                    tick = int(row['tick'])
                    values = {c: float(row[c]) for c in columns}
                except (TypeError, ValueError) as exc:
                    failures.add('load.csv', f'{path}:{line}: bad row: {exc}')
                    continue
                old = rows.get(tick)
                if old is not None and any(not same(old[c], values[c]) for c in columns):
                    failures.add('load.csv', f'{path}:{line}: tick {tick} again, with other values')
                rows.setdefault(tick, values)
    except OSError as exc:
        failures.add('load.csv', f'{path}: cannot read: {exc}')
        return None
    return rows


class TfCheck:
    """Checks /tf's `load` and `load_desired` transforms against load.csv."""

    def __init__(self, rows: dict[int, dict[str, float]] | None, period_s: float, failures: Failures,
                 truth: bool | None = None) -> None:
        self.rows = rows
        self.truth = truth
        self.period_ns = period_s * 1e9
        self.failures = failures
        self.checked = Counter()
        self.max_rotation_error = 0.0

    def message(self, msg, log_time: int) -> None:
        for tf in msg.transforms:
            frame = tf.child_frame_id
            if frame.startswith('grasp_') and self.truth is False:
                self.checked['grasp'] += 1
                continue
            if frame not in TF_FRAMES:
                continue
            if frame == 'load' and self.truth is False:
                self.failures.add('truth', f'/tf at log time {log_time} ns: a load frame without ground truth')
                continue
            if self.rows is None:
                self.failures.add('tf', f'/tf at log time {log_time} ns: {frame} but no usable load.csv')
                continue
            ns = stamp_ns(tf.header.stamp)
            tick = round(ns / self.period_ns)
            where = f'/tf at log time {log_time} ns, child {frame}, stamp {ns} ns (tick {tick})'
            row = self.rows.get(tick)
            if row is None:
                self.failures.add('tf', f'{where}: load.csv has no row of tick {tick}')
                continue
            theta_c, x_c, y_c = TF_FRAMES[frame]
            t, r = tf.transform.translation, tf.transform.rotation
            if not (same(t.x, row[x_c]) and same(t.y, row[y_c]) and t.z == 0.0):
                self.failures.add(
                    'tf',
                    f'{where}: translation ({t.x!r}, {t.y!r}, {t.z!r}) != load.csv '
                    f'({row[x_c]!r}, {row[y_c]!r}, 0.0)',
                )
            theta = row[theta_c]
            want = (0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2))
            error = max(abs(a - b) for a, b in zip((r.x, r.y, r.z, r.w), want))
            if math.isnan(error):
                error = math.inf if not math.isnan(theta) else 0.0
            self.max_rotation_error = max(self.max_rotation_error, error)
            if error > ROTATION_TOLERANCE:
                self.failures.add(
                    'tf',
                    f'{where}: rotation ({r.x!r}, {r.y!r}, {r.z!r}, {r.w!r}) is {error:.3g} from '
                    f'(0, 0, sin(θ/2), cos(θ/2)) of θ = {theta!r}',
                )
            self.checked[frame] += 1


def read_with_rosbags(run_dir: Path, expect_robots: int | None, tf: TfCheck, truth: TruthCheck,
                      failures: Failures) -> Counter | None:
    """(a) and (b): every message decoded by rosbags, counted per topic."""
    counts: Counter[str] = Counter()
    try:
        with AnyReader([run_dir]) as reader:
            types: dict[str, str] = {}
            for c in reader.connections:
                counts.setdefault(c.topic, 0)
                if c.topic in types and types[c.topic] != c.msgtype:
                    failures.add('rosbags', f'{c.topic}: two types, {types[c.topic]} and {c.msgtype}')
                types[c.topic] = c.msgtype
                if c.msgdef.format == MessageDefinitionFormat.NONE:
                    failures.add('rosbags', f'{c.topic} ({c.msgtype}): no message definition in the bag')
                # rosbags checked the hash against the bag's own definition when it opened it;
                # a standard type's must also be Jazzy's own.
                if not c.digest.startswith('RIHS01_'):
                    failures.add('hash', f'{c.topic} ({c.msgtype}): type_description_hash {c.digest!r}, not RIHS01_...')
                elif c.msgtype in JAZZY.fielddefs and c.digest != JAZZY.hash_rihs01(c.msgtype):
                    failures.add('hash', f'{c.topic}: {c.digest} is not Jazzy\'s {c.msgtype} ({JAZZY.hash_rihs01(c.msgtype)})')
            for topic, typ in required_topics(expect_robots).items():
                if topic not in types:
                    failures.add('topics', f'{topic} ({typ}) is missing from the bag')
                elif types[topic] != typ:
                    failures.add('topics', f'{topic} has type {types[topic]}, expected {typ}')
            for conn, log_time, raw in reader.messages():
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # noqa: BLE001
                    failures.add('rosbags', f'{conn.topic} at log time {log_time} ns: cannot decode: {exc}')
                    continue
                counts[conn.topic] += 1
                if conn.topic == '/tf' and conn.msgtype == TF:
                    tf.message(msg, log_time)
                elif conn.topic == TELEMETRY:
                    truth.telemetry(msg, log_time)
    except Exception as exc:  # noqa: BLE001
        failures.add('rosbags', f'{run_dir}: rosbags cannot read the bag: {type(exc).__name__}: {exc}')
        return None
    for topic in required_topics(expect_robots):
        if truth.truth is False and topic in ('/load/pose', '/tf_static'):
            # No load to draw, no load frame to hang the grasps from (they are in /tf).
            if counts.get(topic, 0) > 0:
                failures.add('truth', f'{topic} has {counts[topic]} messages without ground truth')
        elif topic in counts and counts[topic] == 0 and topic not in MAY_BE_EMPTY:
            failures.add('topics', f'{topic} has no message')
    return counts


def read_with_mcap(run_dir: Path, truth: bool | None, failures: Failures) -> tuple[Counter, dict[str, dict]]:
    """(c): every message of every .mcap file decoded by mcap + mcap-ros2-support; (f) each
    file's plant record."""
    counts: Counter[str] = Counter()
    per_file: dict[str, dict] = {}
    records: dict[str, list] = {}
    for path in sorted(run_dir.glob('*.mcap')):
        file_counts: Counter[str] = Counter()
        times: list[int] = []
        try:
            with path.open('rb') as f:
                # One decoder factory per file: it caches decoders by schema id, which is per file.
                reader = make_reader(f, decoder_factories=[DecoderFactory()])
                for _schema, channel, message, _decoded in reader.iter_decoded_messages(log_time_order=False):
                    file_counts[channel.topic] += 1
                    times.append(message.log_time)
                if truth is not None:
                    # A part whose recorder was killed was repaired from its complete chunks: it
                    # has no record of its own (its recorder never closed it); one that has must agree.
                    said = [m.metadata.get('ground_truth') for m in reader.iter_metadata() if m.name == PLANT_RECORD]
                    records[path.name] = said
                    if len(said) > 1 or any(v != str(truth).lower() for v in said):
                        failures.add('truth', f'{path}: {PLANT_RECORD} records say ground_truth {said}, '
                                     f'custom_data {str(truth).lower()}')
        except Exception as exc:  # noqa: BLE001
            failures.add('mcap', f'{path}: cannot read or decode (after {sum(file_counts.values())} messages): '
                         f'{type(exc).__name__}: {exc}')
        counts.update(file_counts)
        per_file[path.name] = {
            'message_count': sum(file_counts.values()),
            'start': min(times) if times else None,
            'end': max(times) if times else None,
        }
    if not per_file:
        failures.add('mcap', f'{run_dir}: no .mcap file')
    if truth is not None and per_file and not any(records.values()):
        failures.add('truth', f'{run_dir}: no .mcap file has a {PLANT_RECORD} record, custom_data says '
                     f'ground_truth {str(truth).lower()}')
    return counts, per_file


def check_metadata(info: dict, decoded: Counter, per_file: dict[str, dict], failures: Failures) -> None:
    """(d): metadata.yaml against what was decoded and the files present."""
    def get(d, key, where):
        if not isinstance(d, dict) or key not in d:
            raise KeyError(f'{where}{key}')
        return d[key]

    try:
        if get(info, 'version', '') != 9:
            failures.add('metadata', f'version {info["version"]!r}, expected 9 (Jazzy)')
        if get(info, 'storage_identifier', '') != 'mcap':
            failures.add('metadata', f'storage_identifier {info["storage_identifier"]!r}, expected mcap')
        listed: dict[str, int] = {}
        for i, t in enumerate(get(info, 'topics_with_message_count', '')):
            meta = get(t, 'topic_metadata', f'topics_with_message_count[{i}].')
            name = get(meta, 'name', f'topics_with_message_count[{i}].topic_metadata.')
            if name in listed:
                failures.add('metadata', f'topic {name} listed twice')
            listed[name] = get(t, 'message_count', f'topics_with_message_count[{i}].')
        for name in sorted(set(listed) | set(decoded)):
            if name not in listed:
                failures.add('metadata', f'topic {name}: {decoded[name]} messages decoded, not in metadata.yaml')
            elif listed[name] != decoded.get(name, 0):
                failures.add('metadata', f'topic {name}: message_count {listed[name]}, decoded {decoded.get(name, 0)}')
        total = sum(decoded.values())
        if get(info, 'message_count', '') != total:
            failures.add('metadata', f'message_count {info["message_count"]}, decoded {total}')

        relative = list(get(info, 'relative_file_paths', ''))
        files = list(get(info, 'files', ''))
        paths = [get(f, 'path', f'files[{i}].') for i, f in enumerate(files)]
        if relative != paths:
            failures.add('metadata', f'relative_file_paths {relative} != the paths of files {paths}')
        present = sorted(per_file)
        if sorted(relative) != present or len(set(relative)) != len(relative):
            failures.add('metadata', f'relative_file_paths {relative}, but the .mcap files present are {present}')
        starts, ends = [], []
        previous_end = None
        for i, f in enumerate(files):
            where = f'files[{i}] ({f.get("path")})'
            seen = per_file.get(f.get('path'))
            if seen is None:
                continue
            count = get(f, 'message_count', f'files[{i}].')
            start = get(get(f, 'starting_time', f'files[{i}].'), 'nanoseconds_since_epoch', f'files[{i}].starting_time.')
            duration = get(get(f, 'duration', f'files[{i}].'), 'nanoseconds', f'files[{i}].duration.')
            if count != seen['message_count']:
                failures.add('metadata', f'{where}: message_count {count}, decoded {seen["message_count"]}')
            if seen['message_count']:
                starts.append(seen['start'])
                ends.append(seen['end'])
                # A split file may start at its predecessor's last time (a tick's commands are
                # logged at the next tick's time): only earlier is back in time.
                if previous_end is not None and seen['start'] < previous_end[1]:
                    warn(f'{where} starts at {seen["start"]} ns, before {previous_end[0]} ends at '
                         f'{previous_end[1]} ns: rosbag2 plays a bag\'s files one after the other, so its '
                         'playback goes back in time here (and repeats what both files hold)')
                previous_end = (f.get('path'), max(seen['end'], previous_end[1] if previous_end else 0))
                if (start, duration) != (seen['start'], seen['end'] - seen['start']):
                    failures.add(
                        'metadata',
                        f'{where}: starting_time {start} ns, duration {duration} ns; its messages span '
                        f'{seen["start"]} .. {seen["end"]} ns',
                    )
        if starts:
            start = get(get(info, 'starting_time', ''), 'nanoseconds_since_epoch', 'starting_time.')
            duration = get(get(info, 'duration', ''), 'nanoseconds', 'duration.')
            if (start, duration) != (min(starts), max(ends) - min(starts)):
                failures.add(
                    'metadata',
                    f'bag starting_time {start} ns, duration {duration} ns; its messages span '
                    f'{min(starts)} .. {max(ends)} ns',
                )
    except (KeyError, TypeError, AttributeError) as exc:
        failures.add('metadata', f'metadata.yaml lacks or misshapes {exc}')


def check(run_dir: Path, expect_robots: int | None) -> tuple[dict, Failures]:
    """Runs every check of RUN_DIR; returns the result object and the failures."""
    failures = Failures()
    if not run_dir.is_dir():
        failures.add('bag', f'{run_dir} is not a directory')
        return {}, failures
    info = load_metadata(run_dir, failures)
    ground_truth = ground_truth_of(info)
    tf = TfCheck(load_rows(run_dir, failures), period_of(info, failures), failures, ground_truth)
    truth = TruthCheck(ground_truth, failures)
    counts = read_with_rosbags(run_dir, expect_robots, tf, truth, failures)
    mcap_counts, per_file = read_with_mcap(run_dir, ground_truth, failures)
    if counts is not None:
        for topic in sorted(set(counts) | set(mcap_counts)):
            if counts.get(topic, 0) != mcap_counts.get(topic, 0):
                failures.add(
                    'mcap',
                    f'{topic}: {mcap_counts.get(topic, 0)} messages in the .mcap files, '
                    f'{counts.get(topic, 0)} read by rosbags',
                )
        if '/tf' in counts and counts['/tf'] > 0:
            if ground_truth is False and tf.checked['grasp'] != counts['/tf'] * (expect_robots or 0):
                failures.add('truth', f'/tf has {tf.checked["grasp"]} grasp frames in {counts["/tf"]} messages, '
                             f'not one per robot ({expect_robots}) in each, without ground truth')
            for frame in TF_FRAMES:
                if tf.checked[frame] == 0 and not (frame == 'load' and ground_truth is False):
                    failures.add('tf', f'/tf has {counts["/tf"]} messages but no transform to {frame}')
    if info is not None:
        check_metadata(info, counts if counts is not None else mcap_counts, per_file, failures)
    counts = counts if counts is not None else Counter()
    result = {
        'messages': sum(counts.values()),
        'topics': dict(sorted(counts.items())),
        'tf_load_checked': tf.checked['load'],
        'tf_desired_checked': tf.checked['load_desired'],
        'max_rotation_error': tf.max_rotation_error,
        'ground_truth': ground_truth is not False,
        'telemetry_checked': truth.checked,
    }
    return result, failures


# ---- self-test ----

# Stand-ins for the project's own types: any definitions do, the checks read them from the bag.
SELF_TEST_TYPES = {
    'cotransport_msgs/msg/RobotState': 'std_msgs/Header header\nuint32 robot\nuint64 tick\nfloat64[3] x\nfloat64[3] v',
    'cotransport_msgs/msg/RobotCommand': 'std_msgs/Header header\nuint32 robot\nuint64 answers_tick\nfloat64[3] f',
    'cotransport_msgs/msg/PlantTelemetry': 'std_msgs/Header header\nuint64 tick\nfloat64[3] load_pose',
    'cotransport_msgs/msg/Event': 'std_msgs/Header header\nuint64 tick\nstring kind\nstring text',
}


def build_bag(run: Path, *, robots: int = 2, period_s: float = 0.002, parts=((0, 40), (60, 90)),
              rotation_offset: float = 0.0, custom_period: bool = True) -> dict[str, int]:
    """Writes a bag of `parts` (tick ranges, one MCAP file each) with rosbags' Writer, its
    metadata.yaml (the parts' metadata merged, as the recorder's writer does) and load.csv.
    Returns the message count per topic."""
    import numpy as np
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    for name, text in SELF_TEST_TYPES.items():
        ts.register(get_types_from_msg(text, name))
    T = ts.types
    infinite = QosTime(9223372036, 854775807)

    def qos(topic):
        durability = QosDurability.TRANSIENT_LOCAL if topic == '/tf_static' else QosDurability.VOLATILE
        return [Qos(QosHistory.UNKNOWN, 0, QosReliability.RELIABLE, durability, infinite, infinite,
                    QosLiveliness.AUTOMATIC, infinite, False)]

    def ns(tick):
        return round(tick * period_s * 1e9)

    def header(tick, frame='world'):
        t = ns(tick)
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=t // 10**9, nanosec=t % 10**9),
                                        frame_id=frame)

    def pose(tick):
        # Values with full mantissas, so that "exactly equal" means something.
        k = tick / 7
        return (0.3 * math.sin(k) - 0.1, 1.0 + math.cos(k) / 3, -2.0 + k / 11)

    def desired(tick):
        k = tick / 9
        return (0.25 * math.sin(k), 1.0 + math.cos(k) / 4, -2.0 + k / 13)

    def transform(tick, frame, p, offset=0.0):
        theta, x, y = p
        v3, q = T['geometry_msgs/msg/Vector3'], T['geometry_msgs/msg/Quaternion']
        return T['geometry_msgs/msg/TransformStamped'](
            header=header(tick), child_frame_id=frame,
            transform=T['geometry_msgs/msg/Transform'](
                translation=v3(x=x, y=y, z=0.0),
                rotation=q(x=0.0, y=0.0, z=math.sin((theta + offset) / 2), w=math.cos((theta + offset) / 2))))

    def pose_stamped(tick, p):
        theta, x, y = p
        return T[POSE_STAMPED](header=header(tick), pose=T['geometry_msgs/msg/Pose'](
            position=T['geometry_msgs/msg/Point'](x=x, y=y, z=0.0),
            orientation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))))

    topics = dict(required_topics(robots))
    topics['/extra/topic'] = 'std_msgs/msg/String'  # tolerated
    counts: Counter[str] = Counter({t: 0 for t in topics})
    run.mkdir(parents=True)
    metas = []
    for n, (first, end) in enumerate(parts, start=1):
        tmp = run.parent / f'{run.name}-part{n}'
        w = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
        w.open()
        conns = {topic: w.add_connection(topic, typ, typestore=ts, offered_qos_profiles=qos(topic))
                 for topic, typ in topics.items()}

        def put(topic, tick, msg):
            w.write(conns[topic], ns(tick), ts.serialize_cdr(msg, topics[topic]))
            counts[topic] += 1

        put('/tf_static', first, T[TF](transforms=[transform(first, f'grasp_{i}', (0.0, 0.1 * i, 0.0))
                                                   for i in range(1, robots + 1)]))
        for tick in range(first, end):
            h = header(tick)
            for i in range(1, robots + 1):
                put(f'/robot/{i}/state', tick, T[ROBOT_TOPICS['state']](
                    header=h, robot=i, tick=tick, x=np.array(pose(tick)), v=np.zeros(3)))
                put(f'/robot/{i}/command', tick, T[ROBOT_TOPICS['command']](
                    header=h, robot=i, answers_tick=tick, f=np.array([0.5, -0.25, float(i)])))
            put('/plant/telemetry', tick, T[COMMON_TOPICS['/plant/telemetry']](
                header=h, tick=tick, load_pose=np.array(pose(tick))))
            if tick % 5 == 0:
                offset = rotation_offset if tick == first + 5 else 0.0
                put('/tf', tick, T[TF](transforms=[transform(tick, 'load', pose(tick), offset),
                                                   transform(tick, 'load_desired', desired(tick))]))
                put('/load/pose', tick, pose_stamped(tick, pose(tick)))
                put('/load/desired', tick, pose_stamped(tick, desired(tick)))
                put('/scene', tick, T[COMMON_TOPICS['/scene']](markers=[]))
                for i in range(1, robots + 1):
                    put(f'/robot/{i}/wrench', tick, T[ROBOT_TOPICS['wrench']](
                        header=header(tick, f'grasp_{i}'), wrench=T['geometry_msgs/msg/Wrench'](
                            force=T['geometry_msgs/msg/Vector3'](x=1.0, y=2.0, z=0.0),
                            torque=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.5))))
        if n == 1:
            put('/events', first, T[COMMON_TOPICS['/events']](header=header(first), tick=first, kind='start', text=''))
        w.close()
        name = 'recording.mcap' if n == 1 else f'recording.{n}.mcap'
        shutil.move(str(tmp / f'{tmp.name}.mcap'), str(run / name))
        meta = YAML(typ='safe').load((tmp / METADATA_FILE).read_text())['rosbag2_bagfile_information']
        shutil.rmtree(tmp)
        meta['files'][0]['path'] = name
        metas.append(meta)

    # One bag of the parts: what bag_metadata.rs writes.
    topic_counts: Counter[str] = Counter()
    topic_meta = {}
    for meta in metas:
        for t in meta['topics_with_message_count']:
            topic_counts[t['topic_metadata']['name']] += t['message_count']
            topic_meta.setdefault(t['topic_metadata']['name'], t['topic_metadata'])
    files = [m['files'][0] for m in metas]
    start = min(f['starting_time']['nanoseconds_since_epoch'] for f in files)
    end = max(f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds'] for f in files)
    info = dict(metas[0])
    info.update({
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(topic_counts.values()),
        'topics_with_message_count': [{'topic_metadata': m, 'message_count': topic_counts[name]}
                                      for name, m in topic_meta.items()],
        'relative_file_paths': [f['path'] for f in files],
        'files': files,
        'custom_data': {'period_s': repr(period_s)} if custom_period else None,
        'ros_distro': 'jazzy',
    })
    with (run / METADATA_FILE).open('w') as f:
        YAML(typ='safe').dump({'rosbag2_bagfile_information': info}, f)

    with (run / 'load.csv').open('w', newline='') as f:
        out = csv.writer(f)
        out.writerow(['tick', 't_s', 'theta', 'x', 'y', 'theta_dot', 'x_dot', 'y_dot',
                      'theta_des', 'x_des', 'y_des', 'tracking_error_m'])
        for first, end in parts:
            for tick in range(first, end):
                out.writerow([tick, repr(tick * period_s), *map(repr, pose(tick)), 0.0, 0.0, 0.0,
                              *map(repr, desired(tick)), 0.0])
    return dict(counts)


def self_test() -> int:
    passed, failed = 0, 0

    def expect(name: str, ok: bool, detail: str = '') -> None:
        nonlocal passed, failed
        if ok:
            passed += 1
            print(f'ok   {name}')
        else:
            failed += 1
            print(f'FAIL {name} {detail}')

    def fails_with(name: str, run: Path, robots: int | None, kind: str, text: str) -> None:
        _, failures = check(run, robots)
        found = any(k == kind and text in t for k, t in failures.items)
        expect(name, found, f'expected a [{kind}] failure with {text!r}, got {failures.items[:5]}')

    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        good = base / 'good'
        counts = build_bag(good)
        result, failures = check(good, 2)
        if failures:
            failures.report(sys.stdout)
        expect('a good two-file bag passes', not failures)
        expect('every message of both files is decoded', result.get('topics') == dict(sorted(counts.items())),
               f'{result.get("topics")} != {counts}')
        tf_messages = sum(1 for part in ((0, 40), (60, 90)) for t in range(*part) if t % 5 == 0)
        expect('every /tf transform is checked',
               (result.get('tf_load_checked'), result.get('tf_desired_checked')) == (tf_messages, tf_messages),
               str(result))
        expect('the rotation error is tiny', result.get('max_rotation_error', 1.0) <= 1e-15, str(result))
        json.dumps(result)

        def variant(name: str) -> Path:
            run = base / name
            shutil.copytree(good, run)
            return run

        fails_with('a missing robot is found', good, 3, 'topics', '/robot/3/state (cotransport_msgs/msg/RobotState) is missing')

        # (f): a bag that says it had no ground truth but draws the load, and whose files say
        # nothing of it.
        for name, value, text in [
            ('no-truth-but-load', 'false', '/load/pose has'),
            ('no-truth-tf', 'false', 'a load frame without ground truth'),
            ('truth-unrecorded', 'true', f'no .mcap file has a {PLANT_RECORD} record'),
        ]:
            run = variant(name)
            info = YAML(typ='safe').load((run / METADATA_FILE).read_text())
            info['rosbag2_bagfile_information']['custom_data'] = {'period_s': '0.002', 'ground_truth': value}
            with (run / METADATA_FILE).open('w') as f:
                YAML(typ='safe').dump(info, f)
            fails_with(f'ground truth: {name} is found', run, 2, 'truth', text)

        run = variant('count')
        text = (run / METADATA_FILE).read_text()
        info = YAML(typ='safe').load(text)
        info['rosbag2_bagfile_information']['topics_with_message_count'][0]['message_count'] += 1
        with (run / METADATA_FILE).open('w') as f:
            YAML(typ='safe').dump(info, f)
        fails_with('a wrong topic count in metadata.yaml is found', run, 2, 'metadata', 'message_count')

        # /tf: a standard type, checked against Jazzy's; /events: a type of cotransport_msgs
        # only, on one topic, checked by rosbags against the bag's definition.
        zeros = 'RIHS01_' + '0' * 64
        for name, topic, digest, kind, text in [
            ('no-hash', '/tf', '', 'hash', "type_description_hash '', not RIHS01_"),
            ('not-jazzys', '/tf', zeros, 'hash', "is not Jazzy's tf2_msgs/msg/TFMessage"),
            ('wrong-hash', '/events', zeros, 'rosbags', 'hash mismatch'),
        ]:
            run = variant(name)
            info = YAML(typ='safe').load((run / METADATA_FILE).read_text())
            topics = info['rosbag2_bagfile_information']['topics_with_message_count']
            t = next(t for t in topics if t['topic_metadata']['name'] == topic)
            t['topic_metadata']['type_description_hash'] = digest
            with (run / METADATA_FILE).open('w') as f:
                YAML(typ='safe').dump(info, f)
            fails_with(f'a {topic} type_description_hash {digest!r} is found', run, 2, kind, text)

        run = variant('ulp')
        rows = (run / 'load.csv').read_text().splitlines()
        cells = rows[11].split(',')  # tick 10, on /tf
        cells[3] = repr(math.nextafter(float(cells[3]), math.inf))
        rows[11] = ','.join(cells)
        (run / 'load.csv').write_text('\n'.join(rows) + '\n')
        fails_with('a load x one ulp off is found', run, 2, 'tf', 'child load, stamp 20000000 ns (tick 10): translation')

        run = variant('extra-file')
        shutil.copy(run / 'recording.2.mcap', run / 'recording.3.mcap')
        fails_with('an .mcap file not in metadata.yaml is found', run, 2, 'metadata', 'the .mcap files present')

        run = variant('missing-file')
        (run / 'recording.2.mcap').unlink()
        fails_with('a listed file that is missing is found', run, 2, 'rosbags', 'rosbags cannot read the bag')

        run = variant('no-period')
        info = YAML(typ='safe').load((run / METADATA_FILE).read_text())
        info['rosbag2_bagfile_information']['custom_data'] = None
        with (run / METADATA_FILE).open('w') as f:
            YAML(typ='safe').dump(info, f)
        fails_with('without period_s, T = 0.001 s is used (and here disagrees)', run, 2, 'tf', '(tick 20)')

        rotated = base / 'rotated'
        build_bag(rotated, rotation_offset=1e-9)
        fails_with('a rotation 1e-9 rad off is found', rotated, 2, 'tf', 'rotation')

        short = base / 'no-tf-row'
        build_bag(short)
        rows = (short / 'load.csv').read_text().splitlines()
        (short / 'load.csv').write_text('\n'.join(r for r in rows if not r.startswith('65,')) + '\n')
        fails_with('a /tf tick without a load.csv row is found', short, 2, 'tf', 'no row of tick 65')

        overlap = base / 'overlap'
        build_bag(overlap, parts=((0, 40), (30, 60)))
        _, failures = check(overlap, 2)
        expect('parts that overlap in time (a restarted recorder) only warn', not failures, str(failures.items[:5]))

    print(f'self-test: {passed} passed, {failed} failed')
    return 0 if failed == 0 else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('run_dir', nargs='?', type=Path, help='the run directory (a rosbag2 bag directory)')
    parser.add_argument('--expect-robots', type=int, metavar='N', help='require the topics of robots 1..N')
    parser.add_argument('--self-test', action='store_true', help='check this script on bags it builds')
    args = parser.parse_args(argv)
    if args.self_test:
        return self_test()
    if args.run_dir is None:
        parser.error('RUN_DIR is required (or --self-test)')
    if args.expect_robots is not None and args.expect_robots < 0:
        parser.error('--expect-robots must be >= 0')
    result, failures = check(args.run_dir, args.expect_robots)
    if failures:
        failures.report()
        return 1
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
