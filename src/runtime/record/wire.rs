//! The recorded form of the iceoryx2 payloads: each `#[repr(C)]` message as the bytes of its
//! in-memory image (fields in declaration order, little-endian, no padding), written and read
//! field by field without `unsafe`, plus a text schema of its layout and a flat list of its
//! fields for divergence reports.
//!
//! Every message type is declared once with `wire_struct!`: the struct literal in `get` fails
//! to compile when a field is added, and compile-time checks hold that the declared fields
//! cover the whole struct at the offsets `std::mem::offset_of!` gives (so the recorded bytes are
//! exactly the shared-memory image on a little-endian machine).

use crate::runtime::ipc::messages::TrajectoryAckMsg;
use crate::runtime::ipc::messages::{
    ControlCommandMsg, ControlStatusMsg, FrameHeaderMsg, JointStateMsg, ObjectListMsg,
    PerceptionAckMsg, PerceptionRequestMsg, SimSceneMsg, ToolPoseMsg, TrackedBoxMsg, TrajectoryMsg,
    WaypointMsg,
};

/// A payload with a fixed little-endian byte form.
pub trait Wire: Sized {
    /// Bytes of the form (equal to `size_of::<Self>()`, checked at compile time).
    const SIZE: usize;
    /// The type's name in schemas.
    const TYPE: &'static str;
    /// Appends the bytes.
    fn put(&self, out: &mut Vec<u8>);
    /// Reads a value from the first [`Wire::SIZE`] bytes; `None` when `b` is shorter.
    fn get(b: &[u8]) -> Option<Self>;
    /// Every scalar field as `(path, value)`, in order.
    fn flat(&self, path: &str, out: &mut Vec<(String, String)>);
    /// Appends the value as JSON (objects by field name; a non-finite float as `null`).
    fn json(&self, out: &mut String);
    /// Whether the type has fields of its own (a struct).
    const COMPOUND: bool = false;
    /// Layout lines (`offset size type name`) of a struct's own fields, `base` its offset.
    fn layout_fields(_base: usize, _indent: usize, _out: &mut String) {}
    /// The layout line of a field `name` of this type at `base`, then its own fields.
    fn layout_field(name: &str, base: usize, indent: usize, out: &mut String) {
        use std::fmt::Write as _;
        let _ = writeln!(
            out,
            "{:indent$}{base:>6} {:>6} {} {name}",
            "",
            Self::SIZE,
            Self::TYPE,
            indent = indent * 2
        );
        if Self::COMPOUND {
            Self::layout_fields(base, indent + 1, out);
        }
    }

    /// The bytes of `self`.
    fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(Self::SIZE);
        self.put(&mut v);
        v
    }

    /// A value from exactly [`Wire::SIZE`] bytes.
    fn from_bytes(b: &[u8]) -> Option<Self> {
        if b.len() == Self::SIZE {
            Self::get(b)
        } else {
            None
        }
    }
}

macro_rules! wire_scalar {
    ($t:ty, $name:literal, $fmt:literal) => {
        impl Wire for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            const TYPE: &'static str = $name;
            fn put(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn get(b: &[u8]) -> Option<Self> {
                let a = b.get(..Self::SIZE)?.try_into().ok()?;
                Some(<$t>::from_le_bytes(a))
            }
            fn flat(&self, path: &str, out: &mut Vec<(String, String)>) {
                out.push((path.to_owned(), format!($fmt, self)));
            }
            fn json(&self, out: &mut String) {
                json_scalar(*self, out);
            }
        }
    };
}

wire_scalar!(u32, "u32", "{}");
wire_scalar!(u64, "u64", "{}");
// `{:?}` prints the shortest text that reads back to the same f64.
wire_scalar!(f64, "f64", "{:?}");

impl<T: Wire, const N: usize> Wire for [T; N] {
    const SIZE: usize = T::SIZE * N;
    const TYPE: &'static str = T::TYPE;
    fn put(&self, out: &mut Vec<u8>) {
        for v in self {
            v.put(out);
        }
    }
    fn get(b: &[u8]) -> Option<Self> {
        let mut items = Vec::with_capacity(N);
        for i in 0..N {
            items.push(T::get(b.get(i * T::SIZE..)?)?);
        }
        items.try_into().ok()
    }
    fn flat(&self, path: &str, out: &mut Vec<(String, String)>) {
        for (i, v) in self.iter().enumerate() {
            v.flat(&format!("{path}[{i}]"), out);
        }
    }
    fn json(&self, out: &mut String) {
        out.push('[');
        for (i, v) in self.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            v.json(out);
        }
        out.push(']');
    }
    fn layout_field(name: &str, base: usize, indent: usize, out: &mut String) {
        use std::fmt::Write as _;
        let _ = writeln!(
            out,
            "{:indent$}{base:>6} {:>6} {}[{N}] {name} (stride {})",
            "",
            Self::SIZE,
            T::TYPE,
            T::SIZE,
            indent = indent * 2
        );
        if T::COMPOUND {
            T::layout_fields(0, indent + 1, out);
        }
    }
}

trait JsonScalar {
    fn write_json(self, out: &mut String);
}

impl JsonScalar for u32 {
    fn write_json(self, out: &mut String) {
        use std::fmt::Write as _;
        let _ = write!(out, "{self}");
    }
}

impl JsonScalar for u64 {
    fn write_json(self, out: &mut String) {
        use std::fmt::Write as _;
        let _ = write!(out, "{self}");
    }
}

impl JsonScalar for f64 {
    fn write_json(self, out: &mut String) {
        use std::fmt::Write as _;
        if self.is_finite() {
            let _ = write!(out, "{self:?}");
        } else {
            out.push_str("null");
        }
    }
}

fn json_scalar(v: impl JsonScalar, out: &mut String) {
    v.write_json(out);
}

/// `T` decoded from `bytes` as JSON text, `None` when the bytes are not a `T`.
#[must_use]
pub fn json_of<T: Wire>(bytes: &[u8]) -> Option<String> {
    let v = T::from_bytes(bytes)?;
    let mut s = String::with_capacity(2 * T::SIZE);
    v.json(&mut s);
    Some(s)
}

fn join(path: &str, field: &str) -> String {
    if path.is_empty() {
        field.to_owned()
    } else {
        format!("{path}.{field}")
    }
}

/// Declares the wire form of a `#[repr(C)]` message: every field, in declaration order.
macro_rules! wire_struct {
    ($t:ident, $name:literal { $($f:ident : $ft:ty),* $(,)? }) => {
        impl Wire for $t {
            const SIZE: usize = 0 $(+ <$ft as Wire>::SIZE)*;
            const TYPE: &'static str = $name;
            const COMPOUND: bool = true;
            fn put(&self, out: &mut Vec<u8>) {
                $( self.$f.put(out); )*
            }
            fn get(b: &[u8]) -> Option<Self> {
                let mut o = 0usize;
                $(
                    let $f = <$ft as Wire>::get(b.get(o..)?)?;
                    o += <$ft as Wire>::SIZE;
                )*
                let _ = o;
                Some(Self { $($f),* })
            }
            fn flat(&self, path: &str, out: &mut Vec<(String, String)>) {
                $( self.$f.flat(&join(path, stringify!($f)), out); )*
            }
            fn json(&self, out: &mut String) {
                out.push('{');
                let mut first = true;
                $(
                    if !first {
                        out.push(',');
                    }
                    first = false;
                    out.push_str(concat!("\"", stringify!($f), "\":"));
                    self.$f.json(out);
                )*
                let _ = first;
                out.push('}');
            }
            fn layout_fields(base: usize, indent: usize, out: &mut String) {
                $(
                    <$ft as Wire>::layout_field(
                        stringify!($f),
                        base + std::mem::offset_of!($t, $f),
                        indent,
                        out,
                    );
                )*
            }
        }
        // The declared fields cover the struct, at its own offsets: no padding, none missed,
        // none out of order.
        const _: () = {
            assert!(<$t as Wire>::SIZE == std::mem::size_of::<$t>());
            let mut o = 0usize;
            $(
                assert!(std::mem::offset_of!($t, $f) == o);
                o += <$ft as Wire>::SIZE;
            )*
            let _ = o;
        };
    };
}

wire_struct!(JointStateMsg, "slp::JointStateMsg" {
    stamp_ns: u64, tick: u64, q_rad: [f64; 7], qd_rad_s: [f64; 7], effort_nm: [f64; 7],
});
wire_struct!(ToolPoseMsg, "slp::ToolPoseMsg" {
    stamp_ns: u64, position_m: [f64; 3], rotation_ijkw: [f64; 4], reference_m: [f64; 3],
    tracking_error_m: f64,
});
wire_struct!(ControlStatusMsg, "slp::ControlStatusMsg" {
    tick: u64, stamp_ns: u64, mode: u32, event: u32, event_seq: u64, active_seq: u64,
    last_started_seq: u64, last_done_seq: u64, last_rejected_seq: u64, reject_code: u32,
    fault_kind: u32, overruns: u64, tracking_error_m: f64, last_settled_seq: u64, settles: u64,
    last_started_stamp_ns: u64,
});
wire_struct!(ControlCommandMsg, "slp::ControlCommandMsg" { seq: u64, kind: u32, reserved: u32 });
wire_struct!(WaypointMsg, "slp::WaypointMsg" { x_m: f64, y_m: f64, z_m: f64, yaw_rad: f64, t_s: f64 });
wire_struct!(TrajectoryMsg, "slp::TrajectoryMsg" {
    seq: u64, len: u32, after: u32,
    waypoints: [WaypointMsg; slp_control::interpolator::MAX_WAYPOINTS],
});
wire_struct!(TrajectoryAckMsg, "slp::TrajectoryAckMsg" {
    seq: u64, accepted: u32, reject_code: u32, time_scale: f64, duration_s: f64,
});
wire_struct!(TrackedBoxMsg, "slp::TrackedBoxMsg" {
    id: u32, reserved: u32, pose: [f64; 3], size_m: [f64; 3], stamp_ns: u64,
});
wire_struct!(ObjectListMsg, "slp::ObjectListMsg" {
    stamp_ns: u64, request_seq: u64, count: u32, reserved: u32,
    objects: [TrackedBoxMsg; crate::runtime::ipc::messages::MAX_OBJECTS],
});
wire_struct!(PerceptionRequestMsg, "slp::PerceptionRequestMsg" {
    seq: u64, stamp_ns: u64, kind: u32, held_out: u32, not_before_ns: u64, point_m: [f64; 3],
    expected: u32, reserved: u32,
});
wire_struct!(PerceptionAckMsg, "slp::PerceptionAckMsg" {
    seq: u64, frame_stamp_ns: u64, ok: u32, code: u32, image_px: [f64; 2], value: f64,
});
wire_struct!(SimSceneMsg, "slp::SimSceneMsg" {
    stamp_ns: u64, count: u32, has_pusher: u32,
    boxes: [[f64; 4]; crate::runtime::ipc::messages::MAX_OBJECTS], pusher_m: [f64; 3], pusher_radius_m: f64,
});
wire_struct!(FrameHeaderMsg, "slp::FrameHeaderMsg" {
    stamp_ns: u64, seq: u64, width_px: u32, height_px: u32,
});

/// The schema text of `T`: what the bytes of one message are.
#[must_use]
pub fn schema_text<T: Wire>(note: &str) -> String {
    let mut s = format!(
        "{}: a Rust #[repr(C)] struct of {} bytes recorded as its memory image: fields in \
         declaration order, little-endian, no padding. u32/u64 unsigned integers, f64 IEEE-754 \
         binary64. {note}\n offset   size type name\n",
        T::TYPE,
        T::SIZE
    );
    T::layout_fields(0, 0, &mut s);
    s
}

/// The fields of `a` and `b` that differ: `(path, a's value, b's value)`.
#[must_use]
pub fn diff<T: Wire>(a: &T, b: &T) -> Vec<(String, String, String)> {
    let mut fa = Vec::new();
    let mut fb = Vec::new();
    a.flat("", &mut fa);
    b.flat("", &mut fb);
    fa.into_iter()
        .zip(fb)
        .filter(|(x, y)| x.1 != y.1)
        .map(|((path, va), (_, vb))| (path, va, vb))
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn bytes_round_trip_and_diff_names_the_field() {
        let mut m = ObjectListMsg {
            stamp_ns: 7,
            request_seq: 3,
            count: 1,
            ..ObjectListMsg::default()
        };
        m.objects[0].pose = [0.5, -0.25, 1.0];
        let b = m.to_bytes();
        assert_eq!(b.len(), std::mem::size_of::<ObjectListMsg>());
        assert_eq!(ObjectListMsg::from_bytes(&b), Some(m));
        assert_eq!(ObjectListMsg::from_bytes(&b[1..]), None);
        let mut moved = m;
        moved.objects[0].pose[0] += 0.01;
        let d = diff(&m, &moved);
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].0, "objects[0].pose[0]");
        assert_eq!(d[0].1, "0.5");
    }

    #[test]
    fn json_is_valid_and_nested_by_field() {
        let mut m = ObjectListMsg {
            stamp_ns: 7,
            count: 1,
            ..ObjectListMsg::default()
        };
        m.objects[0].pose = [0.5, f64::NAN, 1.0];
        let text = json_of::<ObjectListMsg>(&m.to_bytes()).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["stamp_ns"], 7);
        assert_eq!(v["objects"][0]["pose"][0], 0.5);
        assert!(v["objects"][0]["pose"][1].is_null());
        assert_eq!(v["objects"].as_array().unwrap().len(), 16);
        assert_eq!(json_of::<ObjectListMsg>(&[0u8; 3]), None);
    }

    #[test]
    fn schema_lists_every_field_at_its_offset() {
        let s = schema_text::<TrajectoryMsg>("");
        assert!(s.contains("     0      8 u64 seq"), "{s}");
        assert!(
            s.contains("    16   2560 slp::WaypointMsg[64] waypoints"),
            "{s}"
        );
        assert!(s.contains("    32      8 f64 t_s"), "{s}");
    }
}
