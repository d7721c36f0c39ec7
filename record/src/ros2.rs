//! The recording's ROS 2 vocabulary: the message types of the project's own package
//! (`cotransport_msgs`) and the standard ones tools draw, their `ros2msg` definitions, and
//! their CDR encoding (docs/RECORDING.md).
//!
//! The definitions are the `.msg` files under `record/msg/`, embedded verbatim; a type's
//! schema in the bag is its own text followed by every type it depends on, each once, as
//! rosbag2 writes them ([`definition`]). Each Rust struct below mirrors its `.msg` field by
//! field, in order, so that serde's derive *is* the CDR layout; a test decodes every one of
//! them with readers no one here wrote (`tests/python/check_bag.py`).
//!
//! Encoding ([`Cdr`]) writes ROS 2's encapsulation header (CDR, little endian) and then the
//! message into one reused buffer: no allocation per message once the buffer has grown to the
//! largest one. Sequences are written from the data where it is (the `…Seq` types), never
//! collected first.

use std::borrow::Cow;

use serde::ser::{SerializeSeq, Serializer};
use serde::{Deserialize, Serialize};

/// ROS 2's encapsulation header of a little-endian plain CDR message (`CDR_LE`, options 0).
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The `.msg` files the recording uses, by full type name (`pkg/msg/Type`).
const MSG_FILES: &[(&str, &str)] = &[
    ("builtin_interfaces/msg/Time", include_str!("../msg/builtin_interfaces/msg/Time.msg")),
    ("builtin_interfaces/msg/Duration", include_str!("../msg/builtin_interfaces/msg/Duration.msg")),
    ("std_msgs/msg/Header", include_str!("../msg/std_msgs/msg/Header.msg")),
    ("std_msgs/msg/ColorRGBA", include_str!("../msg/std_msgs/msg/ColorRGBA.msg")),
    ("geometry_msgs/msg/Point", include_str!("../msg/geometry_msgs/msg/Point.msg")),
    ("geometry_msgs/msg/Quaternion", include_str!("../msg/geometry_msgs/msg/Quaternion.msg")),
    ("geometry_msgs/msg/Vector3", include_str!("../msg/geometry_msgs/msg/Vector3.msg")),
    ("geometry_msgs/msg/Pose", include_str!("../msg/geometry_msgs/msg/Pose.msg")),
    ("geometry_msgs/msg/PoseStamped", include_str!("../msg/geometry_msgs/msg/PoseStamped.msg")),
    ("geometry_msgs/msg/Transform", include_str!("../msg/geometry_msgs/msg/Transform.msg")),
    ("geometry_msgs/msg/TransformStamped", include_str!("../msg/geometry_msgs/msg/TransformStamped.msg")),
    ("geometry_msgs/msg/Wrench", include_str!("../msg/geometry_msgs/msg/Wrench.msg")),
    ("geometry_msgs/msg/WrenchStamped", include_str!("../msg/geometry_msgs/msg/WrenchStamped.msg")),
    ("tf2_msgs/msg/TFMessage", include_str!("../msg/tf2_msgs/msg/TFMessage.msg")),
    ("sensor_msgs/msg/CompressedImage", include_str!("../msg/sensor_msgs/msg/CompressedImage.msg")),
    ("visualization_msgs/msg/UVCoordinate", include_str!("../msg/visualization_msgs/msg/UVCoordinate.msg")),
    ("visualization_msgs/msg/MeshFile", include_str!("../msg/visualization_msgs/msg/MeshFile.msg")),
    ("visualization_msgs/msg/Marker", include_str!("../msg/visualization_msgs/msg/Marker.msg")),
    ("visualization_msgs/msg/MarkerArray", include_str!("../msg/visualization_msgs/msg/MarkerArray.msg")),
    ("cotransport_msgs/msg/RobotState", include_str!("../msg/cotransport_msgs/msg/RobotState.msg")),
    ("cotransport_msgs/msg/RobotCommand", include_str!("../msg/cotransport_msgs/msg/RobotCommand.msg")),
    ("cotransport_msgs/msg/RobotTruth", include_str!("../msg/cotransport_msgs/msg/RobotTruth.msg")),
    ("cotransport_msgs/msg/PlantTelemetry", include_str!("../msg/cotransport_msgs/msg/PlantTelemetry.msg")),
    ("cotransport_msgs/msg/Event", include_str!("../msg/cotransport_msgs/msg/Event.msg")),
];

/// Type of `/robot/<i>/state`.
pub const ROBOT_STATE: &str = "cotransport_msgs/msg/RobotState";
/// Type of `/robot/<i>/command`.
pub const ROBOT_COMMAND: &str = "cotransport_msgs/msg/RobotCommand";
/// Type of `/plant/telemetry`.
pub const PLANT_TELEMETRY: &str = "cotransport_msgs/msg/PlantTelemetry";
/// Type of `/events`.
pub const EVENT: &str = "cotransport_msgs/msg/Event";
/// Type of `/tf` and `/tf_static`.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// Type of `/robot/<i>/wrench`.
pub const WRENCH_STAMPED: &str = "geometry_msgs/msg/WrenchStamped";
/// Type of `/load/pose` and `/load/desired`.
pub const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
/// Type of `/scene`.
pub const MARKER_ARRAY: &str = "visualization_msgs/msg/MarkerArray";

/// The `.msg` text of `type_name` (`pkg/msg/Type`), if the recording uses that type.
pub fn msg_text(type_name: &str) -> Option<&'static str> {
    MSG_FILES.iter().find(|(n, _)| *n == type_name).map(|(_, t)| *t)
}

/// The types a `.msg` text names in its fields, as rosbag2 names them: as written (`pkg/Type`),
/// a bare `Type` prefixed with the text's own `package`; each once, sorted (rosbag2 keeps them
/// in a `std::set`). Constants have primitive types and are skipped like primitive fields.
fn field_types(text: &str, package: &str) -> Vec<String> {
    const PRIMITIVES: &[&str] = &[
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
        "uint64", "string", "wstring",
    ];
    let mut out = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let Some(ty) = line.split_whitespace().next() else { continue };
        let base = ty.split('[').next().unwrap_or(ty);
        let base = base.split("<=").next().unwrap_or(base);
        if PRIMITIVES.contains(&base) {
            continue;
        }
        let named = if base.contains('/') { base.to_string() } else { format!("{package}/{base}") };
        if !out.contains(&named) {
            out.push(named);
        }
    }
    out.sort();
    out
}

/// `pkg/Type` or `pkg/msg/Type` as the full `pkg/msg/Type`.
fn full_name(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>()[..] {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

/// The full `ros2msg` definition of `type_name` (`pkg/msg/Type`) as rosbag2 (Jazzy) writes it
/// into an MCAP schema: the type's own `.msg` text, then each type it depends on, each once,
/// depth first with every type's dependencies in sorted order, each after a newline, a line of
/// 80 `=` and a line `MSG: pkg/Type` (`local_message_definition_source.cpp`). `None` for a type
/// the recording does not use.
pub fn definition(type_name: &str) -> Option<String> {
    fn append(name: &str, seen: &mut Vec<String>, out: &mut String) -> Option<()> {
        let text = msg_text(&full_name(name))?;
        let package = name.split('/').next().unwrap_or("");
        for dep in field_types(text, package) {
            if seen.contains(&dep) {
                continue;
            }
            seen.push(dep.clone());
            out.push('\n');
            out.push_str(&"=".repeat(80));
            out.push_str("\nMSG: ");
            out.push_str(&dep);
            out.push('\n');
            out.push_str(msg_text(&full_name(&dep))?);
            append(&dep, seen, out)?;
        }
        Some(())
    }
    let mut out = msg_text(type_name)?.to_string();
    append(type_name, &mut Vec::new(), &mut out)?;
    Some(out)
}

/// One field of a type, as ROS 2's type description holds it (`type_description_interfaces`'
/// `Field` and `FieldType`).
struct FieldDescription {
    name: String,
    /// `FieldType.type_id`: the element type, plus 48 (fixed array), 96 (bounded sequence) or
    /// 144 (unbounded sequence).
    type_id: u8,
    /// The array's length or the sequence's bound (0 otherwise).
    capacity: u64,
    /// A bounded string's bound (0 otherwise).
    string_capacity: u64,
    /// `pkg/msg/Type` of a nested type ("" otherwise).
    nested_type_name: String,
}

/// `FieldType`'s id of a primitive element type (`type_description_interfaces/msg/FieldType`).
fn primitive_type_id(name: &str) -> Option<u8> {
    Some(match name {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "char" => 13,
        "wchar" => 14,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        "wstring" => 18,
        _ => return None,
    })
}

/// The fields of a `.msg` text of `package`, in order; constants are not fields. `None` for a
/// line this module cannot read (a bound that is not a number).
fn field_descriptions(text: &str, package: &str) -> Option<Vec<FieldDescription>> {
    let mut out = Vec::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        let Some(ty) = line.split_whitespace().next() else { continue };
        let rest = line[ty.len()..].trim_start();
        let name: String = rest.chars().take_while(|c| !c.is_whitespace() && *c != '=').collect();
        if rest[name.len()..].trim_start().starts_with('=') {
            continue;
        }
        let (element, increment, capacity) = match ty.find('[') {
            None => (ty, 0, 0),
            Some(i) => {
                let bound = ty[i + 1..].strip_suffix(']')?;
                match bound.strip_prefix("<=") {
                    _ if bound.is_empty() => (&ty[..i], 144, 0),
                    Some(n) => (&ty[..i], 96, n.parse().ok()?),
                    None => (&ty[..i], 48, bound.parse().ok()?),
                }
            }
        };
        let (type_id, string_capacity, nested_type_name) = match element.split_once("<=") {
            // Bounded strings: FIELD_TYPE_BOUNDED_STRING (21), _WSTRING (22).
            Some(("string", n)) => (21, n.parse().ok()?, String::new()),
            Some(("wstring", n)) => (22, n.parse().ok()?, String::new()),
            Some(_) => return None,
            None => match primitive_type_id(element) {
                Some(id) => (id, 0, String::new()),
                None if element.contains('/') => (1, 0, full_name(element)),
                None => (1, 0, format!("{package}/msg/{element}")),
            },
        };
        out.push(FieldDescription { name, type_id: type_id + increment, capacity, string_capacity, nested_type_name });
    }
    Some(out)
}

/// `{"type_name": …, "fields": […]}` as Python's `json.dumps` writes it (`", "` and `": "`
/// between items): the text REP 2011 hashes.
fn push_type_description(out: &mut String, type_name: &str, fields: &[FieldDescription]) {
    use std::fmt::Write;
    let _ = write!(out, "{{\"type_name\": \"{type_name}\", \"fields\": [");
    for (i, f) in fields.iter().enumerate() {
        let sep = if i == 0 { "" } else { ", " };
        let _ = write!(
            out,
            "{sep}{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": \"{}\"}}}}",
            f.name, f.type_id, f.capacity, f.string_capacity, f.nested_type_name
        );
    }
    out.push_str("]}");
}

/// The RIHS01 type hash of `type_name` (`pkg/msg/Type`): what a Jazzy publisher announces and
/// rosbag2 records as the topic's `type_description_hash` (REP 2011, "Type Description
/// Distribution"). It is the SHA-256 of the JSON of the type's description — its fields with
/// their type ids, capacities and nested type names, then every type it references, directly or
/// not, sorted by name — the JSON as Python's `json.dumps` writes it (rosidl generates it so).
/// `None` for a type the recording does not use.
pub fn type_hash(type_name: &str) -> Option<String> {
    use sha2::{Digest, Sha256};
    let described = |name: &str| -> Option<Vec<FieldDescription>> {
        let package = name.split('/').next().unwrap_or("");
        let mut fields = field_descriptions(msg_text(name)?, package)?;
        if fields.is_empty() {
            // rosidl gives an empty type one member.
            fields.push(FieldDescription {
                name: "structure_needs_at_least_one_member".into(),
                type_id: 3,
                capacity: 0,
                string_capacity: 0,
                nested_type_name: String::new(),
            });
        }
        Some(fields)
    };
    let own = described(type_name)?;
    let mut referenced: std::collections::BTreeMap<String, Vec<FieldDescription>> = Default::default();
    let mut todo: Vec<String> = own.iter().map(|f| f.nested_type_name.clone()).filter(|n| !n.is_empty()).collect();
    while let Some(name) = todo.pop() {
        if name == type_name || referenced.contains_key(&name) {
            continue;
        }
        let fields = described(&name)?;
        todo.extend(fields.iter().map(|f| f.nested_type_name.clone()).filter(|n| !n.is_empty()));
        referenced.insert(name, fields);
    }
    let mut json = String::from("{\"type_description\": ");
    push_type_description(&mut json, type_name, &own);
    json.push_str(", \"referenced_type_descriptions\": [");
    for (i, (name, fields)) in referenced.iter().enumerate() {
        if i > 0 {
            json.push_str(", ");
        }
        push_type_description(&mut json, name, fields);
    }
    json.push_str("]}");
    let digest = Sha256::digest(json.as_bytes());
    Some(format!("RIHS01_{}", digest.iter().map(|b| format!("{b:02x}")).collect::<String>()))
}

/// A reused CDR output buffer: ROS 2's encapsulation header, then one message.
#[derive(Debug, Default)]
pub struct Cdr {
    buf: Vec<u8>,
}

impl Cdr {
    /// A buffer that holds `capacity` bytes before it grows.
    pub fn with_capacity(capacity: usize) -> Self {
        Self { buf: Vec::with_capacity(capacity) }
    }

    /// Encodes `message` (header included) and returns the bytes; the previous content is
    /// replaced. Fails only on a sequence longer than CDR's 32-bit length.
    pub fn encode<T: Serialize>(&mut self, message: &T) -> Result<&[u8], cdr_encoding::Error> {
        self.buf.clear();
        self.buf.extend_from_slice(&CDR_LE_HEADER);
        cdr_encoding::to_writer::<_, byteorder::LittleEndian, _>(&mut self.buf, message)?;
        Ok(&self.buf)
    }
}

/// Why a message could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Shorter than the encapsulation header, or not little-endian plain CDR.
    #[error("not a little-endian CDR message (encapsulation header {0:02x?})")]
    Encapsulation(Vec<u8>),
    /// The body does not match the type.
    #[error("CDR body: {0}")]
    Body(#[from] cdr_encoding::Error),
}

/// Decodes a CDR message (encapsulation header included) as `T`.
pub fn decode<'de, T: Deserialize<'de>>(data: &'de [u8]) -> Result<T, DecodeError> {
    match data.get(..4) {
        Some(h) if h == CDR_LE_HEADER => {}
        other => return Err(DecodeError::Encapsulation(other.unwrap_or(data).to_vec())),
    }
    Ok(cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(&data[4..])?.0)
}

// ---------------------------------------------------------------------------------------------
// Standard types (builtin_interfaces, std_msgs, geometry_msgs, tf2_msgs, visualization_msgs).

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// A time of `ns` nanoseconds (a simulated time from 0; saturates past 2038).
    pub fn from_ns(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Self { sec, nanosec: (ns % 1_000_000_000) as u32 }
    }

    /// Back to nanoseconds (0 for a negative time).
    pub fn ns(self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header<'a> {
    /// The message's time (here: simulated time).
    pub stamp: Time,
    /// The frame its coordinates are in.
    #[serde(borrow)]
    pub frame_id: Cow<'a, str>,
}

impl<'a> Header<'a> {
    /// A header at `ns` in `frame`.
    pub fn new(ns: u64, frame: &'a str) -> Self {
        Self { stamp: Time::from_ns(ns), frame_id: Cow::Borrowed(frame) }
    }
}

/// `geometry_msgs/msg/Vector3` (also the layout of `geometry_msgs/msg/Point`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Point`: same layout as [`Vector3`].
pub type Point = Vector3;

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// The rotation by `theta` [rad] about z (a planar orientation).
    pub fn about_z(theta: f64) -> Self {
        let (s, c) = (0.5 * theta).sin_cos();
        Self { x: 0.0, y: 0.0, z: s, w: c }
    }
}

impl Default for Quaternion {
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

impl Pose {
    /// A planar pose `(θ, x, y)` [rad, m, m] in 3D (z = 0, rotated about z).
    pub fn planar(p: &[f64; 3]) -> Self {
        Self { position: Point { x: p[1], y: p[2], z: 0.0 }, orientation: Quaternion::about_z(p[0]) }
    }
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped<'a> {
    /// Time and frame.
    #[serde(borrow)]
    pub header: Header<'a>,
    /// The pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation [m].
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

impl Transform {
    /// A planar pose `(θ, x, y)` as a transform.
    pub fn planar(p: &[f64; 3]) -> Self {
        Self { translation: Vector3 { x: p[1], y: p[2], z: 0.0 }, rotation: Quaternion::about_z(p[0]) }
    }
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped<'a> {
    /// Time and parent frame.
    #[serde(borrow)]
    pub header: Header<'a>,
    /// The child frame.
    #[serde(borrow)]
    pub child_frame_id: Cow<'a, str>,
    /// Child in parent.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage` as read back.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage<'a> {
    /// The transforms.
    #[serde(borrow)]
    pub transforms: Vec<TransformStamped<'a>>,
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    /// Force [N].
    pub force: Vector3,
    /// Torque [N m].
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped<'a> {
    /// Time and frame.
    #[serde(borrow)]
    pub header: Header<'a>,
    /// The wrench.
    pub wrench: Wrench,
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRgba {
    /// Red, 0..1.
    pub r: f32,
    /// Green, 0..1.
    pub g: f32,
    /// Blue, 0..1.
    pub b: f32,
    /// Opacity, 0..1.
    pub a: f32,
}

/// An empty CDR sequence (`T[]` with no element, `uint8[]` included).
#[derive(Clone, Copy, Debug, Default)]
pub struct Empty;

impl Serialize for Empty {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_seq(Some(0))?.end()
    }
}

/// `sensor_msgs/msg/CompressedImage`, empty (a marker's unused texture).
#[derive(Clone, Debug, Default, Serialize)]
struct NoImage<'a> {
    header: Header<'a>,
    format: &'a str,
    data: Empty,
}

/// `visualization_msgs/msg/MeshFile`, empty (a marker's unused mesh).
#[derive(Clone, Debug, Default, Serialize)]
struct NoMesh<'a> {
    filename: &'a str,
    data: Empty,
}

/// `visualization_msgs/msg/Marker` with its points in `P` (a sequence of [`Point`]); the
/// texture, mesh, per-point colours and UV coordinates are empty.
#[derive(Clone, Debug, Serialize)]
pub struct Marker<'a, P: Serialize> {
    /// Time and frame.
    pub header: Header<'a>,
    /// Namespace.
    pub ns: &'a str,
    /// Id within the namespace.
    pub id: i32,
    /// Shape ([`ARROW`], [`LINE_STRIP`], …).
    #[serde(rename = "type")]
    pub kind: i32,
    /// [`Marker::ADD`].
    pub action: i32,
    /// Pose in the frame.
    pub pose: Pose,
    /// Size [m] (meaning per shape).
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRgba,
    /// 0: forever (until replaced).
    pub lifetime: Duration,
    /// Moves with its frame.
    pub frame_locked: bool,
    /// The points (line strips, lists, arrows).
    pub points: P,
    colors: Empty,
    texture_resource: &'a str,
    texture: NoImage<'a>,
    uv_coordinates: Empty,
    /// Text (text markers).
    pub text: &'a str,
    mesh_resource: &'a str,
    mesh_file: NoMesh<'a>,
    mesh_use_embedded_materials: bool,
}

impl<'a, P: Serialize> Marker<'a, P> {
    /// `Marker.ADD`.
    pub const ADD: i32 = 0;

    /// A marker of shape `kind` in `header`'s frame, at the frame's origin.
    pub fn new(
        header: Header<'a>,
        ns: &'a str,
        id: i32,
        kind: i32,
        scale: Vector3,
        color: ColorRgba,
        points: P,
    ) -> Self {
        Self {
            header,
            ns,
            id,
            kind,
            action: Self::ADD,
            pose: Pose::default(),
            scale,
            color,
            lifetime: Duration::default(),
            frame_locked: true,
            points,
            colors: Empty,
            texture_resource: "",
            texture: NoImage::default(),
            uv_coordinates: Empty,
            text: "",
            mesh_resource: "",
            mesh_file: NoMesh::default(),
            mesh_use_embedded_materials: false,
        }
    }
}

/// A sequence serialized from an iterator of known length, without collecting it.
pub struct Seq<I>(pub std::cell::Cell<Option<I>>, pub usize);

impl<I> Seq<I> {
    /// The `len` items of `items`.
    pub fn new(items: I, len: usize) -> Self {
        Self(std::cell::Cell::new(Some(items)), len)
    }
}

impl<I> Default for Seq<I> {
    /// An empty sequence.
    fn default() -> Self {
        Self(std::cell::Cell::new(None), 0)
    }
}

impl<T: Serialize, I: Iterator<Item = T>> Serialize for Seq<I> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(self.1))?;
        let mut written = 0;
        if let Some(items) = self.0.take() {
            for item in items.take(self.1) {
                seq.serialize_element(&item)?;
                written += 1;
            }
        }
        if written != self.1 {
            return Err(serde::ser::Error::custom("a sequence had fewer items than its length"));
        }
        seq.end()
    }
}

/// `visualization_msgs/msg/Marker.ARROW`.
pub const ARROW: i32 = 0;
/// `visualization_msgs/msg/Marker.LINE_STRIP`.
pub const LINE_STRIP: i32 = 4;
/// `visualization_msgs/msg/Marker.SPHERE_LIST`.
pub const SPHERE_LIST: i32 = 7;

/// `tf2_msgs/msg/TFMessage` written from a sequence `T` of [`TransformStamped`] (a [`Seq`]).
#[derive(Serialize)]
pub struct TfSeqMessage<T: Serialize> {
    /// The transforms.
    pub transforms: T,
}

/// `visualization_msgs/msg/MarkerArray` of the scene: four markers of their own types, then
/// one marker per item of `arrows`, written in place.
pub struct MarkerArrayOf<A, B, C, D, E> {
    /// The load's outline.
    pub outline: A,
    /// The desired load's outline.
    pub desired: B,
    /// The desired path.
    pub path: C,
    /// The robots.
    pub robots: D,
    /// One force arrow per robot.
    pub arrows: Seq<E>,
}

/// Written as its one field, `Marker[] markers`: a struct adds nothing to its fields in CDR.
impl<A, B, C, D, E, M> Serialize for MarkerArrayOf<A, B, C, D, E>
where
    A: Serialize,
    B: Serialize,
    C: Serialize,
    D: Serialize,
    E: Iterator<Item = M>,
    M: Serialize,
{
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(4 + self.arrows.1))?;
        seq.serialize_element(&self.outline)?;
        seq.serialize_element(&self.desired)?;
        seq.serialize_element(&self.path)?;
        seq.serialize_element(&self.robots)?;
        let mut written = 0;
        for a in self.arrows.0.take().into_iter().flatten().take(self.arrows.1) {
            seq.serialize_element(&a)?;
            written += 1;
        }
        if written != self.arrows.1 {
            return Err(serde::ser::Error::custom("fewer arrows than robots"));
        }
        seq.end()
    }
}

/// `visualization_msgs/msg/MarkerArray` as read back (the fields tools use).
#[derive(Clone, Debug, Deserialize)]
pub struct MarkerArrayRead {
    /// The markers.
    pub markers: Vec<MarkerRead>,
}

/// `visualization_msgs/msg/Marker` as read back.
#[derive(Clone, Debug, Deserialize)]
#[allow(missing_docs)]
pub struct MarkerRead {
    pub header: (Time, String),
    pub ns: String,
    pub id: i32,
    #[serde(rename = "type")]
    pub kind: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRgba,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRgba>,
    pub texture_resource: String,
    pub texture: ((Time, String), String, Vec<u8>),
    pub uv_coordinates: Vec<(f32, f32)>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: (String, Vec<u8>),
    pub mesh_use_embedded_materials: bool,
}

// ---------------------------------------------------------------------------------------------
// The project's own package, cotransport_msgs (record/msg/cotransport_msgs/msg/*.msg).

/// `cotransport_msgs/msg/RobotState`: robot i's sample (fields as in `RobotState.msg`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RobotState<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub tick: u64,
    pub t_s: f64,
    pub position: [f64; 3],
    pub velocity: [f64; 3],
    pub force_n: [f64; 3],
    pub robot: u32,
    pub flags: u32,
    pub published_ns: u64,
    pub epoch_ns: u64,
    pub applied_answers: u64,
    pub law_state: [f64; 8],
    pub force_integral_ns: [f64; 3],
    pub force_integral_world_ns: [f64; 3],
}

/// `cotransport_msgs/msg/RobotCommand`: robot i's command (fields as in `RobotCommand.msg`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RobotCommandMsg<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub answers_tick: u64,
    pub force_n: [f64; 3],
    pub t_local_s: f64,
    pub robot: u32,
    pub flags: u32,
    pub received_ns: u64,
    pub sent_ns: u64,
    pub wake_latency_ns: i64,
    pub allocations: u64,
    pub law_state: [f64; 8],
}

/// `cotransport_msgs/msg/RobotTruth`: one robot's entry in the telemetry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct RobotTruth {
    pub robot: u32,
    pub applied_n: [f64; 3],
    pub true_force_n: [f64; 3],
    pub late: u32,
    pub rejected: u32,
    pub safe: bool,
    pub applied_answers: u64,
}

/// `cotransport_msgs/msg/PlantTelemetry` with its robots' entries in `R` (a [`Seq`] of
/// [`RobotTruth`] when written, a `Vec` when read).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct PlantTelemetryMsg<'a, R> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub tick: u64,
    pub t_s: f64,
    pub flags: u32,
    pub pose: [f64; 3],
    pub velocity: [f64; 3],
    pub deadline_ns: u64,
    pub wake_latency_ns: i64,
    pub commands_taken_ns: u64,
    pub published_ns: u64,
    pub previous_compute_ns: u64,
    pub overruns: u64,
    pub slip_ns: u64,
    pub stall_delay_ns: u64,
    pub allocations: u64,
    pub robots: R,
}

/// `cotransport_msgs/msg/Event`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub struct EventMsg<'a> {
    #[serde(borrow)]
    pub header: Header<'a>,
    pub tick: u64,
    pub t_s: f64,
    #[serde(borrow)]
    pub kind: Cow<'a, str>,
    pub robot: u32,
    #[serde(borrow)]
    pub text: Cow<'a, str>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The standard types' hashes as ROS 2 Jazzy's own definitions give them, computed by the
    /// `rosbags` typestore for Jazzy (`get_typestore(Stores.ROS2_JAZZY).hash_rihs01(name)`),
    /// which shares no code with this one. `std_msgs/msg/Header`'s is the hash rosidl ships.
    #[test]
    fn type_hashes_are_jazzys() {
        for (name, hash) in [
            ("builtin_interfaces/msg/Time", "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"),
            ("std_msgs/msg/Header", "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"),
            ("geometry_msgs/msg/PoseStamped", "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"),
            ("geometry_msgs/msg/WrenchStamped", "8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77"),
            ("tf2_msgs/msg/TFMessage", "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"),
            ("visualization_msgs/msg/MarkerArray", "86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf"),
            ("sensor_msgs/msg/CompressedImage", "15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a"),
        ] {
            assert_eq!(type_hash(name).as_deref(), Some(format!("RIHS01_{hash}").as_str()), "{name}");
        }
        assert!(MSG_FILES.iter().all(|(name, _)| type_hash(name).is_some()));
        assert_eq!(type_hash("std_msgs/msg/String"), None, "a type the recording does not use");
    }

    #[test]
    fn every_definition_resolves_with_its_dependencies() {
        for (name, _) in MSG_FILES {
            let d = definition(name).unwrap_or_else(|| panic!("{name}: a dependency has no .msg file"));
            assert!(
                !d.contains("MSG: builtin_interfaces/Time\n")
                    || d.matches("MSG: builtin_interfaces/Time\n").count() == 1
            );
        }
        let marker = definition(MARKER_ARRAY).unwrap();
        for dep in [
            "MSG: visualization_msgs/Marker\n",
            "MSG: std_msgs/Header\n",
            "MSG: builtin_interfaces/Time\n",
            "MSG: builtin_interfaces/Duration\n",
            "MSG: geometry_msgs/Pose\n",
            "MSG: geometry_msgs/Point\n",
            "MSG: geometry_msgs/Quaternion\n",
            "MSG: geometry_msgs/Vector3\n",
            "MSG: std_msgs/ColorRGBA\n",
            "MSG: sensor_msgs/CompressedImage\n",
            "MSG: visualization_msgs/UVCoordinate\n",
            "MSG: visualization_msgs/MeshFile\n",
        ] {
            assert_eq!(marker.matches(dep).count(), 1, "{dep} in MarkerArray's definition");
        }
        let telemetry = definition(PLANT_TELEMETRY).unwrap();
        assert!(telemetry.contains("MSG: cotransport_msgs/RobotTruth\n"));
    }

    #[test]
    fn a_state_round_trips_and_has_ros2_layout() {
        let mut cdr = Cdr::default();
        let s = RobotState {
            header: Header::new(1_500_000_000, "world"),
            tick: 1500,
            t_s: 1.5,
            position: [0.1, -0.2, f64::NAN],
            robot: 3,
            applied_answers: u64::MAX,
            law_state: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0],
            ..Default::default()
        };
        let bytes = cdr.encode(&s).unwrap().to_vec();
        assert_eq!(&bytes[..4], &CDR_LE_HEADER);
        // Time (8) + frame_id length (4) + "world\0" (6), padded to 8 for the u64 tick.
        assert_eq!(&bytes[4..8], &1i32.to_le_bytes());
        assert_eq!(&bytes[8..12], &500_000_000u32.to_le_bytes());
        assert_eq!(&bytes[12..16], &6u32.to_le_bytes());
        assert_eq!(&bytes[16..22], b"world\0");
        assert_eq!(&bytes[28..36], &1500u64.to_le_bytes());
        let back: RobotState<'_> = decode(&bytes).unwrap();
        assert_eq!(back.tick, 1500);
        assert!(back.position[2].is_nan());
        assert_eq!(back.law_state, s.law_state);
        assert_eq!(back.applied_answers, u64::MAX);
    }

    #[test]
    fn a_sequence_is_written_in_place() {
        let mut cdr = Cdr::default();
        let truths = [RobotTruth { robot: 1, ..Default::default() }, RobotTruth { robot: 2, ..Default::default() }];
        let m = PlantTelemetryMsg {
            header: Header::new(0, "world"),
            tick: 7,
            robots: Seq::new(truths.iter(), 2),
            ..Default::default()
        };
        let bytes = cdr.encode(&m).unwrap().to_vec();
        let back: PlantTelemetryMsg<'_, Vec<RobotTruth>> = decode(&bytes).unwrap();
        assert_eq!(back.tick, 7);
        assert_eq!(back.robots, truths.to_vec());
        assert!(decode::<PlantTelemetryMsg<'_, Vec<RobotTruth>>>(&bytes[..3]).is_err());
    }
}
