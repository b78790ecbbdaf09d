//! Pose records encoded byte by byte into a reused line buffer: the JSON line exactly
//! as `serde_json::to_writer` writes a [`PoseRecord`] (same keys, order, number
//! forms), the CSV row exactly as the `csv` crate wrote the old `String` fields
//! (Rust's `{}` numbers, quotes only where needed). No allocation per field.

use crate::float_text::{push_display, push_json, push_u64};
use crate::pose_output::{PoseFields, PoseRecord};
use crate::pose_units::LengthUnit;

/// The JSON line of `record` (with its `\n`) appended to `out`, lengths in `unit`
/// (`r_mm`, `position_mm`, `position_std_mm` in millimetres).
pub(crate) fn jsonl(record: &PoseRecord, unit: LengthUnit, out: &mut Vec<u8>) {
    // One growth check for the whole line (a refined record is ~600 bytes).
    out.reserve(768);
    let mm = unit == LengthUnit::Millimetres;
    let per_m = unit.per_metre();
    let scaled = |v: [f64; 3]| v.map(|x| x * per_m);
    let mut first = true;
    let first = &mut first;
    if let Some(line) = record.line {
        key(out, first, b"\"line\":");
        push_u64(out, line);
    }
    if let Some(frame) = record.frame {
        key(out, first, b"\"frame\":");
        push_u64(out, frame);
    }
    if let Some(t_s) = record.t_s {
        key(out, first, b"\"t_s\":");
        push_json(out, t_s);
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
        push_json(out, p.r_m * per_m);
        out.extend_from_slice(b",\"alpha_deg\":");
        push_json(out, p.alpha_deg);
        out.extend_from_slice(b",\"beta_deg\":");
        push_json(out, p.beta_deg);
        if mm {
            out.extend_from_slice(b",\"position_mm\":");
        } else {
            out.extend_from_slice(b",\"position_m\":");
        }
        array(out, &scaled(p.position_m));
        out.extend_from_slice(b",\"psi_deg\":");
        push_json(out, p.psi_deg);
        out.extend_from_slice(b",\"theta_deg\":");
        push_json(out, p.theta_deg);
        out.extend_from_slice(b",\"phi_deg\":");
        push_json(out, p.phi_deg);
        out.extend_from_slice(b",\"quat_wxyz\":");
        array(out, &p.quat_wxyz);
        out.extend_from_slice(b",\"residual\":");
        push_json(out, p.residual);
        if let Some(v) = p.position_std_m {
            if mm {
                out.extend_from_slice(b",\"position_std_mm\":");
            } else {
                out.extend_from_slice(b",\"position_std_m\":");
            }
            array(out, &scaled(v));
        }
        if let Some(v) = &p.attitude_std_rad {
            out.extend_from_slice(b",\"attitude_std_rad\":");
            array(out, v);
        }
        if let Some(d) = p.distortion {
            out.extend_from_slice(b",\"distortion\":");
            push_json(out, d);
        }
        if let Some(d) = p.distorted {
            if d {
                out.extend_from_slice(b",\"distorted\":true");
            } else {
                out.extend_from_slice(b",\"distorted\":false");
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
        push_u64(out, u64::from(c));
    }
    if let Some(l) = record.lock {
        key(out, first, b"\"lock\":");
        json_string(out, l);
    }
    if let Some(q) = record.quadrature {
        key(out, first, b"\"quadrature\":");
        push_json(out, q);
    }
    if *first {
        out.push(b'{');
    }
    out.extend_from_slice(b"}\n");
}

/// A JSON key (`quoted` is `"name":`, quotes and colon included) after its `{` (the
/// record's first key) or `,`.
#[inline(always)]
fn key(out: &mut Vec<u8>, first: &mut bool, quoted: &[u8]) {
    out.push(if *first { b'{' } else { b',' });
    *first = false;
    out.extend_from_slice(quoted);
}

/// A JSON array of numbers.
#[inline(always)]
fn array(out: &mut Vec<u8>, values: &[f64]) {
    out.push(b'[');
    for (i, &v) in values.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        push_json(out, v);
    }
    out.push(b']');
}

fn json_string(out: &mut Vec<u8>, s: &str) {
    // serde_json's escaping; writing into a Vec cannot fail.
    let _ = serde_json::to_writer(&mut *out, s);
}

/// The CSV row of `record` (29 fields, 15 more with `sensor_column`: `sensor`,
/// `status` and the tool fields, and its `\n`) appended to `out`, lengths in `unit`.
pub(crate) fn csv_row(
    record: &PoseRecord,
    unit: LengthUnit,
    sensor_column: bool,
    out: &mut Vec<u8>,
) {
    let per_m = unit.per_metre();
    let comma = |out: &mut Vec<u8>| out.push(b',');
    let opt_u64 = |out: &mut Vec<u8>, v: Option<u64>| {
        if let Some(v) = v {
            push_u64(out, v);
        }
    };
    let opt_f64 = |out: &mut Vec<u8>, v: Option<f64>| {
        if let Some(v) = v {
            push_display(out, v);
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
                push_display(out, v);
            }
        }
        None => out.extend_from_slice(&[b','; 14]),
    }
    comma(out);
    csv_field(out, record.error.as_deref().unwrap_or_default());
    match p.and_then(|p| Some((p.position_std_m?, p.attitude_std_rad?))) {
        Some((a, b)) => {
            let [ax, ay, az] = a.map(|x| x * per_m);
            for v in [ax, ay, az, b[0], b[1], b[2]] {
                comma(out);
                push_display(out, v);
            }
        }
        None => out.extend_from_slice(&[b','; 6]),
    }
    comma(out);
    opt_u64(out, record.clipped.map(u64::from));
    comma(out);
    opt_f64(out, p.and_then(|p| p.distortion));
    comma(out);
    if let Some(d) = p.and_then(|p| p.distorted) {
        out.extend_from_slice(if d { b"true" } else { b"false" });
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
                        push_display(out, *x);
                    }
                }
                None => out.extend(std::iter::repeat_n(b',', n)),
            }
        }
    }
    out.push(b'\n');
}

/// A text field as the `csv` crate writes it by default: in double quotes, inner
/// quotes doubled, when it holds a comma, a quote or a line break.
fn csv_field(out: &mut Vec<u8>, s: &str) {
    let bytes = s.as_bytes();
    if !bytes
        .iter()
        .any(|&b| matches!(b, b',' | b'"' | b'\n' | b'\r'))
    {
        out.extend_from_slice(bytes);
        return;
    }
    out.push(b'"');
    for &b in bytes {
        if b == b'"' {
            out.push(b'"');
        }
        out.push(b);
    }
    out.push(b'"');
}
