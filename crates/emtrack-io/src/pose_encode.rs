//! Pose records encoded byte by byte into a reused line buffer: the JSON line exactly
//! as `serde_json::to_writer` writes a [`PoseRecord`] (same keys, order, number
//! forms), the CSV row exactly as the `csv` crate wrote the old `String` fields
//! (Rust's `{}` numbers, quotes only where needed). No allocation per field.

use crate::float_text::{push_display, push_json, push_u64};
use crate::pose_output::{PoseFields, PoseRecord};
use crate::pose_units::LengthUnit;
use crate::shortest::{ROOM, write_fixed};

/// The JSON line of `record` (with its `\n`) appended to `out`, lengths in `unit`
/// (`r_mm`, `position_mm`, `position_std_mm` in millimetres).
pub(crate) fn jsonl(record: &PoseRecord, unit: LengthUnit, out: &mut impl Line) {
    // One growth check for the whole line (a refined record is ~600 bytes).
    out.reserve_line();
    let mm = unit == LengthUnit::Millimetres;
    let per_m = unit.per_metre();
    let scaled = |v: [f64; 3]| v.map(|x| x * per_m);
    let mut first = true;
    let first = &mut first;
    if let Some(line) = record.line {
        key(out, first, b"\"line\":");
        out.uint(line);
    }
    if let Some(frame) = record.frame {
        key(out, first, b"\"frame\":");
        out.uint(frame);
    }
    if let Some(t_s) = record.t_s {
        key(out, first, b"\"t_s\":");
        out.json(t_s);
    }
    if let Some(sensor) = &record.sensor {
        key(out, first, b"\"sensor\":");
        json_string(out, sensor);
    }
    if let Some(status) = record.status {
        key(out, first, b"\"status\":");
        json_string(out, status);
    }
    if let Some(p) = &record.pose {
        // The keys after the first with their commas, as whole constants.
        if mm {
            key(out, first, b"\"r_mm\":");
        } else {
            key(out, first, b"\"r_m\":");
        }
        out.json(p.r_m * per_m);
        out.put(b",\"alpha_deg\":");
        out.json(p.alpha_deg);
        out.put(b",\"beta_deg\":");
        out.json(p.beta_deg);
        if mm {
            out.put(b",\"position_mm\":");
        } else {
            out.put(b",\"position_m\":");
        }
        array(out, &scaled(p.position_m));
        out.put(b",\"psi_deg\":");
        out.json(p.psi_deg);
        out.put(b",\"theta_deg\":");
        out.json(p.theta_deg);
        out.put(b",\"phi_deg\":");
        out.json(p.phi_deg);
        out.put(b",\"quat_wxyz\":");
        array(out, &p.quat_wxyz);
        out.put(b",\"residual\":");
        out.json(p.residual);
        if let Some(v) = p.position_std_m {
            if mm {
                out.put(b",\"position_std_mm\":");
            } else {
                out.put(b",\"position_std_m\":");
            }
            array(out, &scaled(v));
        }
        if let Some(v) = &p.attitude_std_rad {
            out.put(b",\"attitude_std_rad\":");
            array(out, v);
        }
        if let Some(d) = p.distortion {
            out.put(b",\"distortion\":");
            out.json(d);
        }
        if let Some(d) = p.distorted {
            if d {
                out.put(b",\"distorted\":true");
            } else {
                out.put(b",\"distorted\":false");
            }
        }
    }
    let t = &record.tool;
    let lengths: [(&[&[u8]; 2], _); 2] = [
        (
            &[b"\"tip_position_m\":", b"\"tip_position_mm\":"],
            t.tip_position_m,
        ),
        (
            &[
                b"\"to_reference_position_m\":",
                b"\"to_reference_position_mm\":",
            ],
            t.to_reference_position_m,
        ),
    ];
    for (names, v) in lengths {
        if let Some(v) = v {
            key(out, first, names[usize::from(mm)]);
            array(out, &scaled(v));
        }
    }
    if let Some(q) = &t.to_reference_quat_wxyz {
        key(out, first, b"\"to_reference_quat_wxyz\":");
        array(out, q);
    }
    if let Some(v) = t.tip_to_reference_position_m {
        key(
            out,
            first,
            if mm {
                b"\"tip_to_reference_position_mm\":"
            } else {
                b"\"tip_to_reference_position_m\":"
            },
        );
        array(out, &scaled(v));
    }
    if let Some(e) = &record.error {
        key(out, first, b"\"error\":");
        json_string(out, e);
    }
    if let Some(c) = record.clipped {
        key(out, first, b"\"clipped\":");
        out.uint(u64::from(c));
    }
    if let Some(l) = record.lock {
        key(out, first, b"\"lock\":");
        json_string(out, l);
    }
    if let Some(q) = record.quadrature {
        key(out, first, b"\"quadrature\":");
        out.json(q);
    }
    if *first {
        out.put_byte(b'{');
    }
    out.put(b"}\n");
}

/// A JSON key (`quoted` is `"name":`, quotes and colon included) after its `{` (the
/// record's first key) or `,`.
#[inline(always)]
fn key(out: &mut impl Line, first: &mut bool, quoted: &[u8]) {
    out.put_byte(if *first { b'{' } else { b',' });
    *first = false;
    out.put(quoted);
}

/// A JSON array of numbers.
#[inline(always)]
fn array(out: &mut impl Line, values: &[f64]) {
    out.put_byte(b'[');
    for (i, &v) in values.iter().enumerate() {
        if i > 0 {
            out.put_byte(b',');
        }
        out.json(v);
    }
    out.put_byte(b']');
}

fn json_string(out: &mut impl Line, s: &str) {
    out.json_str(s);
}

/// The CSV row of `record` (29 fields, 15 more with `sensor_column`: `sensor`,
/// `status` and the tool fields, and its `\n`) appended to `out`, lengths in `unit`.
pub(crate) fn csv_row<L: Line>(
    record: &PoseRecord,
    unit: LengthUnit,
    sensor_column: bool,
    out: &mut L,
) {
    let per_m = unit.per_metre();
    let comma = |out: &mut L| out.put_byte(b',');
    let opt_u64 = |out: &mut L, v: Option<u64>| {
        if let Some(v) = v {
            out.uint(v);
        }
    };
    let opt_f64 = |out: &mut L, v: Option<f64>| {
        if let Some(v) = v {
            out.display(v);
        }
    };
    opt_u64(out, record.line);
    comma(out);
    opt_u64(out, record.frame);
    comma(out);
    opt_f64(out, record.t_s);
    let p: Option<&PoseFields> = record.pose.as_ref();
    match p {
        Some(p) => {
            let [x, y, z] = p.position_m.map(|x| x * per_m);
            let [w, qx, qy, qz] = p.quat_wxyz;
            // One flat array: a chain of iterators costs a state check per number.
            let cells = [
                p.r_m * per_m,
                p.alpha_deg,
                p.beta_deg,
                x,
                y,
                z,
                p.psi_deg,
                p.theta_deg,
                p.phi_deg,
                w,
                qx,
                qy,
                qz,
                p.residual,
            ];
            for v in cells {
                comma(out);
                out.display(v);
            }
        }
        None => out.put(&[b','; 14]),
    }
    comma(out);
    csv_field(out, record.error.as_deref().unwrap_or_default());
    match p.and_then(|p| Some((p.position_std_m?, p.attitude_std_rad?))) {
        Some((a, b)) => {
            let [ax, ay, az] = a.map(|x| x * per_m);
            for v in [ax, ay, az, b[0], b[1], b[2]] {
                comma(out);
                out.display(v);
            }
        }
        None => out.put(&[b','; 6]),
    }
    comma(out);
    opt_u64(out, record.clipped.map(u64::from));
    comma(out);
    opt_f64(out, p.and_then(|p| p.distortion));
    comma(out);
    if let Some(d) = p.and_then(|p| p.distorted) {
        out.put(if d { b"true" } else { b"false" });
    }
    comma(out);
    csv_field(out, record.lock.unwrap_or_default());
    comma(out);
    opt_f64(out, record.quadrature);
    if sensor_column {
        comma(out);
        csv_field(out, record.sensor.as_deref().unwrap_or_default());
        comma(out);
        csv_field(out, record.status.unwrap_or_default());
        let t = &record.tool;
        let scaled = |v: Option<[f64; 3]>| v.map(|v| v.map(|x| x * per_m));
        let (tip, rel, tip_rel) = (
            scaled(t.tip_position_m),
            scaled(t.to_reference_position_m),
            scaled(t.tip_to_reference_position_m),
        );
        let cells: [(Option<&[f64]>, usize); 4] = [
            (tip.as_ref().map(|v| &v[..]), 3),
            (rel.as_ref().map(|v| &v[..]), 3),
            (t.to_reference_quat_wxyz.as_ref().map(|v| &v[..]), 4),
            (tip_rel.as_ref().map(|v| &v[..]), 3),
        ];
        for (v, n) in cells {
            match v {
                Some(v) => {
                    for x in v {
                        comma(out);
                        out.display(*x);
                    }
                }
                None => {
                    for _ in 0..n {
                        comma(out);
                    }
                }
            }
        }
    }
    out.put_byte(b'\n');
}

/// A text field as the `csv` crate writes it by default: in double quotes, inner
/// quotes doubled, when it holds a comma, a quote or a line break.
fn csv_field(out: &mut impl Line, s: &str) {
    let bytes = s.as_bytes();
    if !bytes
        .iter()
        .any(|&b| matches!(b, b',' | b'"' | b'\n' | b'\r'))
    {
        out.put(bytes);
        return;
    }
    out.put_byte(b'"');
    for &b in bytes {
        if b == b'"' {
            out.put_byte(b'"');
        }
        out.put_byte(b);
    }
    out.put_byte(b'"');
}

/// Where a record's line is built: the reused `Vec` (any record), or [`FixedLine`] (a
/// record of bounded length, the usual one). The encoders above are written once over
/// this, so both give the same bytes.
pub(crate) trait Line {
    /// Room for a whole line, where growth is checked.
    fn reserve_line(&mut self);
    /// Bytes as they are.
    fn put(&mut self, bytes: &[u8]);
    /// One byte.
    fn put_byte(&mut self, byte: u8);
    /// A number as serde_json writes it ([`push_json`]).
    fn json(&mut self, v: f64);
    /// A number as `{}` writes it ([`push_display`]).
    fn display(&mut self, v: f64);
    /// An unsigned integer.
    fn uint(&mut self, v: u64);
    /// A JSON string with serde_json's escaping.
    fn json_str(&mut self, s: &str);
}

impl Line for Vec<u8> {
    #[inline(always)]
    fn reserve_line(&mut self) {
        self.reserve(768);
    }
    #[inline(always)]
    fn put(&mut self, bytes: &[u8]) {
        self.extend_from_slice(bytes);
    }
    #[inline(always)]
    fn put_byte(&mut self, byte: u8) {
        self.push(byte);
    }
    #[inline(always)]
    fn json(&mut self, v: f64) {
        push_json(self, v);
    }
    #[inline(always)]
    fn display(&mut self, v: f64) {
        push_display(self, v);
    }
    #[inline(always)]
    fn uint(&mut self, v: u64) {
        push_u64(self, v);
    }
    fn json_str(&mut self, s: &str) {
        // serde_json's escaping; writing into a Vec cannot fail.
        let _ = serde_json::to_writer(&mut *self, s);
    }
}

/// Bytes of a [`FixedLine`]. A record without free text has at most 45 numbers (the
/// pose, the tool fields, `t_s`, `quadrature`), keys, three integers and the status
/// and lock names: under 2 KiB with [`ROOM`] when every number is of ≤ 25 bytes, as
/// the fast writer's and every JSON number are. Only a CSV number outside the fast
/// writer's range can be longer (`{}` of `1e300` has 301 digits): it is taken while
/// the line stays within half of the array, else the line is [`FixedLine::overflowed`].
pub(crate) const FIXED_LINE: usize = 8192;

/// A line built in a fixed array with a cursor: numbers go straight into it
/// ([`write_fixed`], zmij for the rest), keys as constant-size copies, no growth
/// check. For records without free text (`error`, `sensor`), whose length is bounded
/// ([`FIXED_LINE`]).
pub(crate) struct FixedLine<'a> {
    buf: &'a mut [u8; FIXED_LINE],
    len: usize,
    overflowed: bool,
}

impl<'a> FixedLine<'a> {
    /// An empty line in `buf`.
    pub(crate) fn new(buf: &'a mut [u8; FIXED_LINE]) -> Self {
        Self {
            buf,
            len: 0,
            overflowed: false,
        }
    }

    /// Whether a long number did not fit: the line is incomplete, to be built again in
    /// a `Vec`.
    pub(crate) fn overflowed(&self) -> bool {
        self.overflowed
    }

    /// The line so far.
    pub(crate) fn bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// The room for the next number.
    #[inline(always)]
    fn room(&mut self) -> &mut [u8; ROOM] {
        (&mut self.buf[self.len..self.len + ROOM])
            .try_into()
            .expect("a fixed line has room for a number")
    }

    /// `v` through the fast writer, or `slow` (zmij's forms) into a `Vec` and copied.
    #[inline(always)]
    fn number(&mut self, v: f64, slow: fn(&mut Vec<u8>, f64)) {
        match write_fixed(self.room(), v) {
            Some(n) => self.len += n,
            None => self.slow_number(v, slow),
        }
    }

    #[inline(never)]
    fn slow_number(&mut self, v: f64, slow: fn(&mut Vec<u8>, f64)) {
        let mut text = Vec::with_capacity(32);
        slow(&mut text, v);
        if self.len + text.len() > FIXED_LINE / 2 {
            self.overflowed = true;
            return;
        }
        self.put(&text);
    }
}

impl Line for FixedLine<'_> {
    #[inline(always)]
    fn reserve_line(&mut self) {}
    #[inline(always)]
    fn put(&mut self, bytes: &[u8]) {
        self.buf[self.len..self.len + bytes.len()].copy_from_slice(bytes);
        self.len += bytes.len();
    }
    #[inline(always)]
    fn put_byte(&mut self, byte: u8) {
        self.buf[self.len] = byte;
        self.len += 1;
    }
    #[inline(always)]
    fn json(&mut self, v: f64) {
        self.number(v, push_json);
    }
    #[inline(always)]
    fn display(&mut self, v: f64) {
        self.number(v, push_display);
    }
    #[inline(always)]
    fn uint(&mut self, v: u64) {
        self.put(itoa::Buffer::new().format(v).as_bytes());
    }
    fn json_str(&mut self, s: &str) {
        let mut text = Vec::with_capacity(s.len() + 2);
        let _ = serde_json::to_writer(&mut text, s);
        self.put(&text);
    }
}
