//! Tajima DST: writer (byte-exact, notes §1) and a strict, never-panicking
//! reader.
//!
//! A DST file is a 512-byte ASCII header, then 3-byte balanced-ternary
//! records (±121 units of 0.1 mm per axis, +y up), then `00 00 F3`. DST has
//! no trim code: a run of jumps is read as a trim, so a trim is written as
//! `trim_jumps` zero-sum jumps (pyembroidery's pattern) before the travel.
//!
//! It is NOT a general pattern editor: it writes the needle path it is given
//! (splitting long moves), and reads files back into records and needle
//! events; it does not resize, reorder or add lock stitches.

use super::frame::{MachineEvent, Step, for_each_step};
use crate::needle::{NeedleEvent, NeedleKind};
use serde::Serialize;

/// Largest displacement per axis in one record, in 0.1 mm.
pub const MAX_UNITS: i32 = 121;
/// Size of the header.
pub const HEADER_LEN: usize = 512;
/// The end record.
pub const END: [u8; 3] = [0x00, 0x00, 0xF3];
/// The colour-change (stop) record.
pub const COLOR_CHANGE: [u8; 3] = [0x00, 0x00, 0xC3];

/// What one record does after its move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DstCommand {
    /// Move, then penetrate.
    Stitch,
    /// Move without penetrating.
    Jump,
    /// Stop for a colour change (`..C3`).
    ColorChange,
    /// pyembroidery's sequin-mode toggle (`..43`); read, never written.
    SequinMode,
}

/// One decoded record (END excluded): DST-native displacement (+y up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct DstRecord {
    pub dx: i32,
    pub dy: i32,
    pub command: DstCommand,
}

/// Encode one stitch or jump record; `None` if a displacement exceeds
/// ±121 or the command is not a movement. Greedy balanced ternary with the
/// same thresholds as pyembroidery and libembroidery (notes §1.3), looked
/// up per axis: the two axes use disjoint bits, so a record is the OR of
/// its x bits, its y bits and the command bits.
pub fn encode_record(dx: i32, dy: i32, command: DstCommand) -> Option<[u8; 3]> {
    if dx.abs() > MAX_UNITS || dy.abs() > MAX_UNITS {
        return None;
    }
    let base = match command {
        DstCommand::Stitch => 0x03,
        DstCommand::Jump => 0x83,
        DstCommand::ColorChange | DstCommand::SequinMode => return None,
    };
    let x = ENCODE_X[(dx + MAX_UNITS) as usize];
    let y = ENCODE_Y[(dy + MAX_UNITS) as usize];
    Some([x[0] | y[0], x[1] | y[1], x[2] | y[2] | base])
}

/// (byte, bit for +w, bit for −w, w) of one axis at weights 81, 27, 9, 3, 1.
type AxisBits = [(usize, u8, u8, i32); 5];
const X_BITS: AxisBits = [
    (2, 0x04, 0x08, 81),
    (1, 0x04, 0x08, 27),
    (0, 0x04, 0x08, 9),
    (1, 0x01, 0x02, 3),
    (0, 0x01, 0x02, 1),
];
const Y_BITS: AxisBits = [
    (2, 0x20, 0x10, 81),
    (1, 0x20, 0x10, 27),
    (0, 0x20, 0x10, 9),
    (1, 0x80, 0x40, 3),
    (0, 0x80, 0x40, 1),
];

/// The record bits of every displacement −121..=121 on one axis.
const fn encode_table(bits: &AxisBits) -> [[u8; 3]; 243] {
    let mut t = [[0u8; 3]; 243];
    let mut i = 0;
    while i < 243 {
        let mut r = i as i32 - MAX_UNITS;
        let mut k = 0;
        while k < 5 {
            let (byte, plus, minus, w) = bits[k];
            // Take ±w when |r| > w/2, i.e. the remainder's nearest multiple.
            if r > w / 2 {
                t[i][byte] |= plus;
                r -= w;
            } else if r < -(w / 2) {
                t[i][byte] |= minus;
                r += w;
            }
            k += 1;
        }
        assert!(r == 0, "balanced ternary covers ±121 exactly");
        i += 1;
    }
    t
}

static ENCODE_X: [[u8; 3]; 243] = encode_table(&X_BITS);
static ENCODE_Y: [[u8; 3]; 243] = encode_table(&Y_BITS);

const fn bit(b: u8, n: u32) -> i8 {
    ((b >> n) & 1) as i8
}

const fn decode_tables() -> [[(i8, i8); 256]; 3] {
    let mut t = [[(0i8, 0i8); 256]; 3];
    let mut v = 0;
    while v < 256 {
        let b = v as u8;
        // byte 0: y+1 y−1 y+9 y−9 x−9 x+9 x−1 x+1 (bits 7..0)
        t[0][v] = (
            bit(b, 0) - bit(b, 1) + 9 * (bit(b, 2) - bit(b, 3)),
            bit(b, 7) - bit(b, 6) + 9 * (bit(b, 5) - bit(b, 4)),
        );
        // byte 1: y+3 y−3 y+27 y−27 x−27 x+27 x−3 x+3
        t[1][v] = (
            3 * (bit(b, 0) - bit(b, 1)) + 27 * (bit(b, 2) - bit(b, 3)),
            3 * (bit(b, 7) - bit(b, 6)) + 27 * (bit(b, 5) - bit(b, 4)),
        );
        // byte 2: jump colour y+81 y−81 x−81 x+81 1 1
        t[2][v] = (81 * (bit(b, 2) - bit(b, 3)), 81 * (bit(b, 5) - bit(b, 4)));
        v += 1;
    }
    t
}

static DECODE: [[(i8, i8); 256]; 3] = decode_tables();

/// Decode one record's displacement (DST-native, +y up).
pub fn decode_displacement(r: [u8; 3]) -> (i32, i32) {
    let a = DECODE[0][r[0] as usize];
    let b = DECODE[1][r[1] as usize];
    let c = DECODE[2][r[2] as usize];
    (
        a.0 as i32 + b.0 as i32 + c.0 as i32,
        a.1 as i32 + b.1 as i32 + c.1 as i32,
    )
}

/// Options of the DST writer.
#[derive(Debug, Clone)]
pub(crate) struct WriteOptions<'a> {
    pub label: &'a str,
    pub trim_jumps: usize,
    /// Hoop half-size in units: the trim pattern stays inside it.
    pub hoop_half: (i32, i32),
}

/// The writer's body plus the header numbers it implies.
struct Body {
    bytes: Vec<u8>,
    records: usize,
    color_changes: usize,
    /// The frame's position after the last record, from the start point.
    pos: (i32, i32),
    /// How far the frame goes from the start point: +x, −x, +y, −y, over
    /// every record (a trim's jumps included: the frame moves for them too).
    reach: [i32; 4],
}

impl Body {
    fn push(&mut self, dx: i32, dy: i32, command: DstCommand) {
        let r = encode_record(dx, dy, command).expect("moves are split to ±121 before encoding");
        self.bytes.extend_from_slice(&r);
        self.records += 1;
        self.pos = (self.pos.0 + dx, self.pos.1 + dy);
        let [px, mx, py, my] = &mut self.reach;
        *px = (*px).max(self.pos.0);
        *mx = (*mx).max(-self.pos.0);
        *py = (*py).max(self.pos.1);
        *my = (*my).max(-self.pos.1);
    }
    fn raw(&mut self, r: [u8; 3]) {
        self.bytes.extend_from_slice(&r);
        self.records += 1;
    }
}

/// The header numbers that overflow their fixed-width field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("DST header field {field}: {value} does not fit (at most {max})")]
pub struct HeaderOverflow {
    pub field: &'static str,
    pub value: usize,
    pub max: usize,
}

/// Write machine events (positions already checked to be within
/// ±`MAX_ABS_UNITS`) as a complete DST file.
pub(crate) fn write(events: &[MachineEvent], o: &WriteOptions) -> Result<Vec<u8>, HeaderOverflow> {
    let mut body = Body {
        // The header is filled in once its numbers are known; the body is
        // written behind it so a million records are not copied again.
        bytes: {
            let mut b = Vec::with_capacity(HEADER_LEN + events.len() * 3 + 64);
            b.resize(HEADER_LEN, b' ');
            b
        },
        records: 0,
        color_changes: 0,
        pos: (0, 0),
        reach: [0; 4],
    };
    for_each_step(events, MAX_UNITS, o.trim_jumps, |step| match step {
        Step::Stitch(dx, dy) => body.push(dx, dy, DstCommand::Stitch),
        Step::Jump(dx, dy) => body.push(dx, dy, DstCommand::Jump),
        Step::Trim { at } => trim_pattern(&mut body, at, o),
        Step::ColorChange => {
            body.raw(COLOR_CHANGE);
            body.color_changes += 1;
        }
    });
    body.raw(END);

    // Extents from the start point (the hoop centre) in DST orientation,
    // whether or not the design contains it (notes §1.9), over every record.
    let [px, mx, py, my] = body.reach;
    let (ax, ay) = events.last().map_or((0, 0), |e| (e.x, e.y));
    if body.records > 9_999_999 {
        return Err(HeaderOverflow {
            field: "ST",
            value: body.records,
            max: 9_999_999,
        });
    }
    if body.color_changes > 999 {
        return Err(HeaderOverflow {
            field: "CO",
            value: body.color_changes,
            max: 999,
        });
    }
    let sign = |v: i32| if v < 0 { '-' } else { '+' };
    let header = format!(
        "LA:{:<16}\rST:{:>7}\rCO:{:>3}\r+X:{:>5}\r-X:{:>5}\r+Y:{:>5}\r-Y:{:>5}\rAX:{}{:>5}\rAY:{}{:>5}\rMX:+{:>5}\rMY:+{:>5}\rPD:******\r\x1a",
        o.label,
        body.records,
        body.color_changes,
        px,
        mx,
        py,
        my,
        sign(ax),
        ax.abs(),
        sign(ay),
        ay.abs(),
        0,
        0
    );
    debug_assert!(header.len() <= HEADER_LEN);
    let mut out = body.bytes;
    out[..header.len()].copy_from_slice(header.as_bytes());
    Ok(out)
}

/// `trim_jumps` jumps netting to zero, which machines read as a trim.
/// pyembroidery's pattern swings ±(0.2, −0.2) mm about the needle; where
/// that would leave the hoop, swing toward the hoop centre instead.
fn trim_pattern(body: &mut Body, at: (i32, i32), o: &WriteOptions) {
    let k = o.trim_jumps.max(1);
    let inside = |p: (i32, i32)| p.0.abs() <= o.hoop_half.0 && p.1.abs() <= o.hoop_half.1;
    let (vx, vy) = (2, -2);
    let standard = inside((at.0 + vx, at.1 + vy)) && inside((at.0 - vx, at.1 - vy));
    let toward = |c: i32| if c > 0 { -2 } else { 2 };
    let (tx, ty) = (toward(at.0), toward(at.1));
    let mut prev = (0i32, 0i32); // offsets from `at`
    for i in 1..=k {
        let off = if i == k {
            (0, 0)
        } else if standard {
            if i % 2 == 1 { (vx, vy) } else { (-vx, -vy) }
        } else if i % 2 == 1 {
            (tx, ty)
        } else {
            (2 * tx, 2 * ty)
        };
        body.push(off.0 - prev.0, off.1 - prev.1, DstCommand::Jump);
        prev = off;
    }
}

/// The header fields of a DST file, as read. Numbers are `None` when the
/// field is absent.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DstHeader {
    /// `LA`, spaces trimmed (bytes that are not UTF-8 are replaced).
    pub label: Option<String>,
    /// `ST`: record count claimed by the writer (conventions differ, §1.9).
    pub st: Option<i64>,
    /// `CO`: colour changes claimed by the writer.
    pub co: Option<i64>,
    pub plus_x: Option<i64>,
    pub minus_x: Option<i64>,
    pub plus_y: Option<i64>,
    pub minus_y: Option<i64>,
    pub ax: Option<i64>,
    pub ay: Option<i64>,
    pub mx: Option<i64>,
    pub my: Option<i64>,
    /// `PD` and any extension fields (`AU`, `CP`, `TC`, …), in file order.
    pub other: Vec<(String, String)>,
}

/// A DST file as read: header, records (END excluded), bytes after END.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DstDesign {
    pub header: DstHeader,
    pub records: Vec<DstRecord>,
    /// Bytes after the END record (a `0x1A` trailer is common).
    pub trailing_bytes: usize,
    /// Whether the body ends with the END record 00 00 F3. Only
    /// [`read_salvaging`] returns a design without one.
    pub has_end: bool,
    /// Bytes after the last whole record of a body cut inside a record
    /// (1 or 2; 0 otherwise). Only [`read_salvaging`] returns such a design.
    pub truncated_bytes: usize,
    /// Header fields that could not be read, each as the error [`read`]
    /// would refuse the file with (offset and reason); the fields read are
    /// in `header`. Only [`read_salvaging`] returns any.
    pub header_problems: Vec<String>,
}

/// How much of a damaged file is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reading {
    /// Every structural fault is an error.
    Strict,
    /// The records are read whatever the header says (its faults listed),
    /// to the end of the file when END is missing, and a record cut short
    /// at the end of the file is counted rather than refused.
    Salvaging,
}

/// Why a DST file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DstReadError {
    #[error(
        "DST file is {len} bytes, shorter than the {HEADER_LEN}-byte header plus an end record"
    )]
    TooShort { len: usize },
    #[error("DST header at byte {offset}: {reason}")]
    Header { offset: usize, reason: String },
    #[error(
        "DST record {index} at byte {offset}: byte 2 is {byte:#04x}, which lacks the two low bits every record sets"
    )]
    BadRecord {
        index: usize,
        offset: usize,
        byte: u8,
    },
    #[error(
        "DST body is truncated: {len} bytes end inside record {index} (byte {offset}) without the end record 00 00 F3"
    )]
    Truncated {
        len: usize,
        index: usize,
        offset: usize,
    },
    #[error("DST body has no end record 00 00 F3 after {records} records")]
    MissingEnd { records: usize },
}

/// Read a DST file. Strict on structure (header fields well formed, every
/// record complete with its fixed bits, an END record), tolerant of header
/// variants (CR or LF separators, missing fields, extension fields, a
/// missing 0x1A, space or NUL padding, an `ST` that disagrees). Never panics.
pub fn read(bytes: &[u8]) -> Result<DstDesign, DstReadError> {
    read_with(bytes, Reading::Strict)
}

/// As [`read`], but for a tool that reports what a machine will do with
/// any file, which must still say what is there when [`read`] would refuse
/// it (machines ignore the header; some generators and cut copies leave
/// out the END record). Header fields that cannot be read are listed in
/// `header_problems` and left out of `header`; a body without the END
/// record is read to the end of the file (`has_end` false), and one cut
/// inside its last record keeps its whole records (`truncated_bytes`).
/// A 512-byte header with no record is a design of no record. Refused
/// still: a file shorter than the header, and a record without the fixed
/// bits every record sets (no longer a DST body).
pub fn read_salvaging(bytes: &[u8]) -> Result<DstDesign, DstReadError> {
    read_with(bytes, Reading::Salvaging)
}

fn read_with(bytes: &[u8], how: Reading) -> Result<DstDesign, DstReadError> {
    let min = match how {
        Reading::Strict => HEADER_LEN + 3,
        Reading::Salvaging => HEADER_LEN,
    };
    if bytes.len() < min {
        return Err(DstReadError::TooShort { len: bytes.len() });
    }
    let (header, header_problems) = parse_header(&bytes[..HEADER_LEN], how)?;
    let body = &bytes[HEADER_LEN..];
    let mut records = Vec::with_capacity(body.len() / 3);
    let mut chunks = body.chunks_exact(3);
    for (index, c) in chunks.by_ref().enumerate() {
        let r = [c[0], c[1], c[2]];
        let offset = HEADER_LEN + 3 * index;
        if r[2] & 0x03 != 0x03 {
            return Err(DstReadError::BadRecord {
                index,
                offset,
                byte: r[2],
            });
        }
        // pyembroidery's decision order (notes §1.3).
        let command = if r[2] & 0xF3 == 0xF3 {
            let trailing = bytes.len() - offset - 3;
            return Ok(DstDesign {
                header,
                records,
                trailing_bytes: trailing,
                has_end: true,
                truncated_bytes: 0,
                header_problems,
            });
        } else if r[2] & 0xC3 == 0xC3 {
            DstCommand::ColorChange
        } else if r[2] & 0x43 == 0x43 {
            DstCommand::SequinMode
        } else if r[2] & 0x83 == 0x83 {
            DstCommand::Jump
        } else {
            DstCommand::Stitch
        };
        let (dx, dy) = decode_displacement(r);
        records.push(DstRecord { dx, dy, command });
    }
    let truncated_bytes = chunks.remainder().len();
    if truncated_bytes > 0 && how == Reading::Strict {
        return Err(DstReadError::Truncated {
            len: bytes.len(),
            index: records.len(),
            offset: HEADER_LEN + 3 * records.len(),
        });
    }
    if how == Reading::Salvaging {
        return Ok(DstDesign {
            header,
            records,
            trailing_bytes: 0,
            has_end: false,
            truncated_bytes,
            header_problems,
        });
    }
    Err(DstReadError::MissingEnd {
        records: records.len(),
    })
}

/// The header's fields, and (salvaging) the faults of those that could not
/// be read; strictly, the first fault is the error.
fn parse_header(h: &[u8], how: Reading) -> Result<(DstHeader, Vec<String>), DstReadError> {
    let end = h.iter().position(|&b| b == 0x1A).unwrap_or(h.len());
    let text = &h[..end];
    let mut out = DstHeader::default();
    let mut problems = Vec::new();
    let blank = |b: u8| b == b' ' || b == 0;
    if text.iter().all(|&b| blank(b) || b == b'\r' || b == b'\n') {
        // Some generators leave the header empty; the body still stands.
        return Ok((out, problems));
    }
    // Strictly a fault refuses the file; salvaging, it is listed and the
    // field skipped, since machines sew the records whatever it says.
    let mut fault = |e: DstReadError| match how {
        Reading::Strict => Err(e),
        Reading::Salvaging => {
            problems.push(e.to_string());
            Ok(())
        }
    };
    let mut start = 0;
    let mut first = true;
    while start < text.len() {
        let stop = text[start..]
            .iter()
            .position(|&b| b == b'\r' || b == b'\n')
            .map_or(text.len(), |p| start + p);
        let field = &text[start..stop];
        let offset = start;
        start = stop + 1;
        let lead = field.iter().take_while(|&&b| blank(b)).count();
        let field = &field[lead..];
        if field.iter().all(|&b| blank(b)) {
            continue;
        }
        let bad = |reason: String| DstReadError::Header {
            offset: offset + lead,
            reason,
        };
        if field.len() < 3 || field[2] != b':' || !field[..2].iter().all(|b| b.is_ascii_graphic()) {
            fault(bad(format!(
                "expected a field `XX:value`, found {:?}",
                String::from_utf8_lossy(&field[..field.len().min(16)])
            )))?;
            first = false;
            continue;
        }
        let name = String::from_utf8_lossy(&field[..2]).to_string();
        if first && name != "LA" {
            fault(bad(format!(
                "the header must start with `LA:`, found `{name}:`"
            )))?;
        }
        first = false;
        let raw = &field[3..];
        if name == "LA" {
            // Labels are free text in the wild (non-UTF-8 names, #83).
            let s = String::from_utf8_lossy(raw);
            out.label = Some(s.trim_matches(|c| c == ' ' || c == '\0').to_string());
            continue;
        }
        if !raw
            .iter()
            .all(|&b| b.is_ascii() && (b.is_ascii_graphic() || blank(b) || b == b'\t'))
        {
            fault(bad(format!(
                "field {name} holds bytes that are not printable ASCII"
            )))?;
            continue;
        }
        let value = String::from_utf8_lossy(raw)
            .trim_matches(|c| c == ' ' || c == '\0')
            .to_string();
        let slot = match name.as_str() {
            "ST" => Some(&mut out.st),
            "CO" => Some(&mut out.co),
            "+X" => Some(&mut out.plus_x),
            "-X" => Some(&mut out.minus_x),
            "+Y" => Some(&mut out.plus_y),
            "-Y" => Some(&mut out.minus_y),
            "AX" => Some(&mut out.ax),
            "AY" => Some(&mut out.ay),
            "MX" => Some(&mut out.mx),
            "MY" => Some(&mut out.my),
            _ => None,
        };
        match slot {
            Some(slot) => match parse_number(&value) {
                Ok(v) => *slot = Some(v),
                Err(why) => fault(bad(format!("field {name} {why}: {value:?}")))?,
            },
            None => out.other.push((name, value)),
        }
    }
    Ok((out, problems))
}

/// `"+   10"`, `"-  250"`, `"     4"`, `"0"`: sign, optional spaces, digits.
/// The error says why not, to follow `field XX`.
fn parse_number(s: &str) -> Result<i64, &'static str> {
    let s = s.trim();
    let nan = "is not a number";
    let (neg, rest) = match s.as_bytes().first().ok_or(nan)? {
        b'+' => (false, s[1..].trim_start()),
        b'-' => (true, s[1..].trim_start()),
        _ => (false, s),
    };
    if rest.is_empty() || !rest.bytes().all(|b| b.is_ascii_digit()) {
        return Err(nan);
    }
    // No header field is wider than 12 digits; more is not a count.
    if rest.len() > 12 {
        return Err("is too large a number");
    }
    let v: i64 = rest.parse().map_err(|_| nan)?;
    Ok(if neg { -v } else { v })
}

/// Counts of a record list as machines read it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RecordCounts {
    pub stitch_records: usize,
    pub jump_records: usize,
    pub color_changes: usize,
    pub sequin_mode_records: usize,
}

impl DstDesign {
    /// Records in the file, the END record included when there is one.
    pub fn record_total(&self) -> usize {
        self.records.len() + usize::from(self.has_end)
    }

    /// The bounding box (min x, min y, max x, max y, machine units, +y up)
    /// of every position the frame is driven to, record by record: a run of
    /// jump records collapses to one event in `machine_events`, so a frame
    /// driven out and back (or on through a point nothing is sewn at) is
    /// only seen here. `None` without records.
    pub fn travel_bounds(&self) -> Option<[i32; 4]> {
        let mut pos = (0i64, 0i64);
        let mut b: Option<[i64; 4]> = None;
        for r in &self.records {
            pos = (pos.0 + r.dx as i64, pos.1 + r.dy as i64);
            b = Some(match b {
                None => [pos.0, pos.1, pos.0, pos.1],
                Some([x0, y0, x1, y1]) => {
                    [x0.min(pos.0), y0.min(pos.1), x1.max(pos.0), y1.max(pos.1)]
                }
            });
        }
        let c = |v: i64| v.clamp(i32::MIN as i64, i32::MAX as i64) as i32;
        b.map(|[x0, y0, x1, y1]| [c(x0), c(y0), c(x1), c(y1)])
    }

    /// Record counts by command.
    pub fn record_counts(&self) -> RecordCounts {
        let mut c = RecordCounts::default();
        for r in &self.records {
            match r.command {
                DstCommand::Stitch => c.stitch_records += 1,
                DstCommand::Jump => c.jump_records += 1,
                DstCommand::ColorChange => c.color_changes += 1,
                DstCommand::SequinMode => c.sequin_mode_records += 1,
            }
        }
        c
    }

    /// The needle path, in mm about the start point (the hoop centre) with
    /// y down like the library frame; see [`DstDesign::machine_events`].
    pub fn needle_events(&self, trim_jumps: usize) -> Vec<NeedleEvent> {
        self.machine_events(trim_jumps)
            .iter()
            .map(|e| NeedleEvent {
                kind: e.kind,
                x: e.x as f64 / 10.0,
                y: -(e.y as f64) / 10.0,
            })
            .collect()
    }

    /// The needle path in machine units about the start point (+y up): a
    /// stitch record is a stitch; a run of jump records is one jump to its
    /// end, or one trim when it has at least `trim_jumps` records after
    /// stitching (how machines read it); a colour change takes the jumps
    /// after it as its move. Null jump runs that are not trims are dropped:
    /// they move nothing. Positions beyond ±2^31 units saturate.
    pub fn machine_events(&self, trim_jumps: usize) -> Vec<MachineEvent> {
        let mut out = Vec::with_capacity(self.records.len());
        let mut pos = (0i64, 0i64);
        let mut run_start = pos;
        let mut run = 0usize;
        let mut color = false;
        let mut sewing = false;
        let at = |kind, p: (i64, i64)| MachineEvent {
            kind,
            x: p.0.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
            y: p.1.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
        };
        let flush = |out: &mut Vec<MachineEvent>,
                     pos,
                     run_start,
                     run: &mut usize,
                     color: &mut bool,
                     sewing: &mut bool| {
            if *color {
                out.push(at(NeedleKind::ColorChange, pos));
                *sewing = false;
            } else if *run >= trim_jumps.max(1) && *sewing {
                out.push(at(NeedleKind::Trim, pos));
                *sewing = false;
            } else if *run > 0 && pos != run_start {
                out.push(at(NeedleKind::Jump, pos));
            }
            *run = 0;
            *color = false;
        };
        for r in &self.records {
            match r.command {
                DstCommand::Stitch => {
                    flush(&mut out, pos, run_start, &mut run, &mut color, &mut sewing);
                    pos = (pos.0 + r.dx as i64, pos.1 + r.dy as i64);
                    out.push(at(NeedleKind::Stitch, pos));
                    sewing = true;
                }
                DstCommand::Jump | DstCommand::SequinMode => {
                    if run == 0 {
                        run_start = pos;
                    }
                    pos = (pos.0 + r.dx as i64, pos.1 + r.dy as i64);
                    run += 1;
                }
                DstCommand::ColorChange => {
                    flush(&mut out, pos, run_start, &mut run, &mut color, &mut sewing);
                    pos = (pos.0 + r.dx as i64, pos.1 + r.dy as i64);
                    run_start = pos;
                    color = true;
                }
            }
        }
        flush(&mut out, pos, run_start, &mut run, &mut color, &mut sewing);
        out
    }

    /// Where the header disagrees with the records (a user's check of a
    /// file from anywhere). Conventions differ between writers (notes
    /// §1.9), so these are findings, not errors.
    pub fn header_findings(&self) -> Vec<String> {
        let mut f = Vec::new();
        let h = &self.header;
        let c = self.record_counts();
        let with_end = self.record_total() as i64;
        if self.truncated_bytes > 0 {
            f.push(format!(
                "the file is cut inside record {}: its last {} byte(s) are not a whole record and are not read",
                self.records.len() + 1,
                self.truncated_bytes
            ));
        }
        if !self.has_end {
            f.push(format!(
                "the body has no END record 00 00 F3: it stops after record {}, where a machine may refuse the file or stop without ending the design",
                self.records.len()
            ));
        }
        if let Some(st) = h.st
            && st != with_end
        {
            f.push(format!(
                "ST says {st}, the file has {with_end} records{}",
                if self.has_end {
                    " including END"
                } else {
                    " and no END"
                }
            ));
        }
        if let Some(co) = h.co
            && co != c.color_changes as i64
        {
            f.push(format!(
                "CO says {co}, the file has {} colour changes",
                c.color_changes
            ));
        }
        // Extents of the needle path's positions (a trim's swing is not
        // part of the design), from the start point.
        // Every record's position counts: the frame travels through all of
        // them, the jumps of a trim included.
        let (mut px, mut mx, mut py, mut my) = (0i64, 0i64, 0i64, 0i64);
        let (mut x, mut y) = (0i64, 0i64);
        for r in &self.records {
            x += r.dx as i64;
            y += r.dy as i64;
            px = px.max(x);
            mx = mx.max(-x);
            py = py.max(y);
            my = my.max(-y);
        }
        let (hpx, hmx, hpy, hmy) = (h.plus_x, h.minus_x, h.plus_y, h.minus_y);
        if hpy == Some(my) && hmy == Some(py) && py != my {
            f.push(format!(
                "+Y/-Y are swapped (+Y {}, -Y {}; the records reach {py} up and {my} down)",
                hpy.unwrap_or(0),
                hmy.unwrap_or(0)
            ));
        } else {
            for (name, claimed, real) in [
                ("+X", hpx, px),
                ("-X", hmx, mx),
                ("+Y", hpy, py),
                ("-Y", hmy, my),
            ] {
                if let Some(v) = claimed
                    && v != real
                {
                    f.push(format!("{name} says {v}, the records reach {real}"));
                }
            }
        }
        for (name, claimed, real) in [("AX", h.ax, x), ("AY", h.ay, y)] {
            if let Some(v) = claimed
                && v != real
            {
                f.push(format!("{name} says {v}, the records end at {real}"));
            }
        }
        f
    }
}

/// The fuzzing oracle (used by `fuzz/` and by the corpus replay test):
/// read `bytes`, and if they are accepted, check what the reader promises:
/// every stitch or jump record re-encodes to the same displacement, the
/// needle path has no more events than records, and the statistics and the
/// safety report of the path are computed without panicking. Panics only
/// when a promise is broken.
pub fn fuzz_check(bytes: &[u8]) {
    let Ok(d) = read(bytes) else { return };
    for r in &d.records {
        if let DstCommand::Stitch | DstCommand::Jump = r.command {
            let b = encode_record(r.dx, r.dy, r.command).expect("decoded records are within ±121");
            assert_eq!(decode_displacement(b), (r.dx, r.dy));
        }
    }
    for trim_jumps in [1, 3, 1000] {
        let events = d.machine_events(trim_jumps);
        assert!(events.len() <= d.records.len());
        let _ = super::safety::report(
            &events,
            &crate::needle::MachineLimits::default(),
            trim_jumps,
        );
    }
    let _ = d.header_findings();
    let _ = d.needle_events(3);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.chars().filter(|c| !c.is_whitespace()).collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// Every record vector of notes §1.4 (checked against pyembroidery 1.5.1).
    const VECTORS: &[(i32, i32, &str, &str)] = &[
        (1, 0, "010003", "010083"),
        (-1, 0, "020003", "020083"),
        (0, 1, "800003", "800083"),
        (0, -1, "400003", "400083"),
        (3, 0, "000103", ""),
        (0, 3, "008003", ""),
        (9, 0, "040003", ""),
        (0, 9, "200003", ""),
        (27, 0, "000403", ""),
        (0, 27, "002003", ""),
        (81, 0, "000007", "000087"),
        (0, 81, "000023", "0000a3"),
        (10, 0, "050003", ""),
        (0, -10, "500003", ""),
        (45, 20, "58a807", "58a887"),
        (-12, 64, "a81223", "a812a3"),
        (50, -50, "82aa17", "82aa97"),
        (100, 0, "090407", "090487"),
        (2, -2, "824103", "824183"),
        (-4, 4, "828203", "828283"),
        (0, -83, "", "804093"),
        (0, -84, "", "004093"),
        (121, 121, "a5a527", "a5a5a7"),
        (-121, -121, "5a5a1b", "5a5a9b"),
    ];

    #[test]
    fn record_vectors_encode_and_decode_byte_for_byte() {
        for &(dx, dy, st, jp) in VECTORS {
            for (want, cmd) in [(st, DstCommand::Stitch), (jp, DstCommand::Jump)] {
                if want.is_empty() {
                    continue;
                }
                let got = encode_record(dx, dy, cmd).unwrap();
                assert_eq!(got.to_vec(), hex(want), "({dx}, {dy}) {cmd:?}");
                assert_eq!(decode_displacement(got), (dx, dy));
            }
        }
        assert_eq!(encode_record(122, 0, DstCommand::Stitch), None);
        assert_eq!(encode_record(0, -122, DstCommand::Jump), None);
    }

    #[test]
    fn every_displacement_round_trips() {
        for dx in -121..=121 {
            for dy in (-121..=121).step_by(11) {
                let r = encode_record(dx, dy, DstCommand::Stitch).unwrap();
                assert_eq!(decode_displacement(r), (dx, dy));
                assert_eq!(r[2] & 0xC3, 0x03, "never mistaken for a jump/colour/end");
            }
        }
    }

    use crate::export::{ExportConfig, Format, Placement, export, safety};
    use crate::needle::MachineLimits;
    use crate::needle::NeedleEvent;

    fn at_origin() -> ExportConfig {
        ExportConfig {
            placement: Placement::Origin {
                x_mm: 0.0,
                y_mm: 0.0,
            },
            ..Default::default()
        }
    }

    fn header(fields: &[&str]) -> Vec<u8> {
        let mut h: Vec<u8> = fields.concat().into_bytes();
        h.push(0x1A);
        h.resize(HEADER_LEN, b' ');
        h
    }

    #[test]
    fn three_stitch_file_matches_the_pyembroidery_vector() {
        // notes §1.5: pyembroidery's (0,0), (10,0), (10,10) y-down, i.e. the
        // last stitch 1 mm *down*. Library frame is y-down too.
        let ev = [
            NeedleEvent::stitch(0.0, 0.0),
            NeedleEvent::stitch(1.0, 0.0),
            NeedleEvent::stitch(1.0, 1.0),
        ];
        let out = export(&ev, Format::Dst, &at_origin()).unwrap();
        let mut want = hex(
            "4c413a556e7469746c656420202020202020200d53543a202020202020340d434f3a2020300d
             2b583a20202031300d2d583a20202020300d2b593a20202031300d2d593a20202020300d4158
             3a2b20202031300d41593a2d20202031300d4d583a2b20202020300d4d593a2b20202020300d
             50443a2a2a2a2a2a2a0d1a",
        );
        assert_eq!(want.len(), 125);
        // pyembroidery swaps +Y/-Y (notes §1.9): by DST's meaning (+y up) a
        // design 1 mm below the start has +Y 0 and -Y 10. Patch its bytes.
        let swapped = b"+Y:   10\r-Y:    0\r";
        let fixed = b"+Y:    0\r-Y:   10\r";
        let at = want
            .windows(swapped.len())
            .position(|w| w == swapped)
            .unwrap();
        want[at..at + swapped.len()].copy_from_slice(fixed);
        want.resize(HEADER_LEN, 0x20);
        want.extend(hex("000003 050003 500003 0000f3"));
        assert_eq!(out.bytes.len(), 524);
        assert_eq!(out.bytes, want);
    }

    #[test]
    fn long_stitch_trim_colour_change_matches_the_pyembroidery_body() {
        // notes §1.5, second vector (pyembroidery's y-down units / 10 = mm).
        let ev = [
            NeedleEvent::stitch(0.0, 0.0),
            NeedleEvent::stitch(30.0, 0.0),
            NeedleEvent::trim(30.0, 25.0),
            NeedleEvent::stitch(30.0, 25.0),
            NeedleEvent::stitch(31.0, 25.0),
            NeedleEvent {
                kind: NeedleKind::ColorChange,
                x: 31.0,
                y: 25.0,
            },
            NeedleEvent::stitch(32.0, 25.0),
        ];
        // A 30 mm stitch breaks the 12.1 mm limit: refused by default.
        let refused = export(&ev, Format::Dst, &at_origin()).unwrap_err();
        assert!(
            refused
                .to_string()
                .starts_with("refused: max_stitch_mm: stitch at event 1 is 30.00 mm"),
            "{refused}"
        );
        let cfg = ExportConfig {
            allow_limit_violations: true,
            ..at_origin()
        };
        let out = export(&ev, Format::Dst, &cfg).unwrap();
        let body = hex("000003 090487 090487 090407
             824183 828283 824183
             804093 004093 804093
             000003 050003
             0000c3
             050003 0000f3");
        assert_eq!(out.bytes.len(), 557);
        assert_eq!(&out.bytes[HEADER_LEN..], &body[..]);
        // Header: ST counts every record including END (15; pyembroidery's
        // 13 counts the 3-jump trim once, notes §1.9); +Y/-Y by DST meaning,
        // over every record: the trim's first jump (824183) takes the frame
        // 0.2 mm up (DST +y) from the start line, so +Y is 2 where
        // pyembroidery, which adds the trim's jumps after measuring, has 0.
        let want = header(&[
            "LA:Untitled        \r",
            "ST:     15\r",
            "CO:  1\r",
            "+X:  320\r-X:    0\r+Y:    2\r-Y:  250\r",
            "AX:+  320\rAY:-  250\r",
            "MX:+    0\rMY:+    0\rPD:******\r",
        ]);
        assert_eq!(&out.bytes[..HEADER_LEN], &want[..]);
    }

    #[test]
    fn extents_come_from_the_real_bounds_not_their_absolute_values() {
        // A design entirely right of and above the start: (5..10, 2..4) mm
        // in DST orientation. abs() of bounds would give -X 50, -Y 20.
        let cfg = at_origin();
        let ev = [
            NeedleEvent::stitch(5.0, -2.0),
            NeedleEvent::stitch(10.0, -4.0),
        ];
        let out = export(&ev, Format::Dst, &cfg).unwrap();
        let d = read(&out.bytes).unwrap();
        assert_eq!(
            (
                d.header.plus_x,
                d.header.minus_x,
                d.header.plus_y,
                d.header.minus_y
            ),
            (Some(100), Some(0), Some(40), Some(0))
        );
        // The first stitch is reached by a jump from the hoop centre, not sewn from it.
        assert_eq!(d.records[0].command, DstCommand::Jump);
        assert_eq!(
            d.records[1],
            DstRecord {
                dx: 0,
                dy: 0,
                command: DstCommand::Stitch
            }
        );
    }

    #[test]
    fn extents_cover_a_trims_jumps_and_agree_with_the_reader() {
        // A trim at the design's right edge: its zero-sum jumps step 0.2 mm
        // past every penetration, and the frame travels there too.
        let cfg = at_origin();
        let ev = [
            NeedleEvent::stitch(0.0, 0.0),
            NeedleEvent::stitch(10.0, 0.0),
            NeedleEvent::trim(10.0, 0.0),
            NeedleEvent::jump(0.0, -5.0),
            NeedleEvent::stitch(0.0, -5.0),
            NeedleEvent::stitch(5.0, -5.0),
        ];
        let out = export(&ev, Format::Dst, &cfg).unwrap();
        let d = read(&out.bytes).unwrap();
        let (mut x, mut y, mut px, mut py, mut mx, mut my) = (0, 0, 0, 0, 0, 0);
        for r in &d.records {
            x += r.dx as i64;
            y += r.dy as i64;
            (px, py, mx, my) = (px.max(x), py.max(y), mx.max(-x), my.max(-y));
        }
        assert!(px > 100, "the trim's jumps pass x = 10 mm: {px}");
        assert_eq!(
            (
                d.header.plus_x,
                d.header.minus_x,
                d.header.plus_y,
                d.header.minus_y
            ),
            (Some(px), Some(mx), Some(py), Some(my))
        );
        assert!(d.header_findings().is_empty(), "{:?}", d.header_findings());
    }

    #[test]
    fn reader_decodes_the_vectors_and_a_third_party_style_file() {
        // The real-world file's conventions (notes §1.8): ST counts END,
        // bare colour changes, trailing 0x1A after END, short label, LF.
        let mut f = header(&[
            "LA:0.3x1 IN\r",
            "ST:      5\r",
            "CO:  1\r",
            "+X:   10\n-X:    0\r",
            "AU:someone\r",
        ]);
        f.extend(hex("000083 050003 0000c3 800003 0000f3 1a"));
        let d = read(&f).unwrap();
        assert_eq!(d.header.label.as_deref(), Some("0.3x1 IN"));
        assert_eq!(
            (d.header.st, d.header.co, d.header.plus_x),
            (Some(5), Some(1), Some(10))
        );
        assert_eq!(
            d.header.other,
            vec![("AU".to_string(), "someone".to_string())]
        );
        assert_eq!(d.trailing_bytes, 1);
        let c = d.record_counts();
        assert_eq!(
            (c.stitch_records, c.jump_records, c.color_changes),
            (2, 1, 1)
        );
        let ev = d.needle_events(3);
        assert_eq!(
            ev,
            vec![
                NeedleEvent::stitch(1.0, 0.0),
                NeedleEvent {
                    kind: NeedleKind::ColorChange,
                    x: 1.0,
                    y: 0.0
                },
                NeedleEvent::stitch(1.0, -0.1),
            ]
        );
    }

    #[test]
    fn reader_refuses_broken_files_with_a_reason() {
        let ok = {
            let mut f = header(&["LA:x\r"]);
            f.extend(hex("050003 050003 0000f3"));
            f
        };
        assert!(read(&ok).is_ok());
        assert_eq!(read(&ok[..100]), Err(DstReadError::TooShort { len: 100 }));
        // Cut inside a record and before END.
        let e = read(&ok[..ok.len() - 4]).unwrap_err();
        assert!(matches!(e, DstReadError::Truncated { index: 1, .. }), "{e}");
        // Whole records but no END.
        let e = read(&ok[..ok.len() - 3]).unwrap_err();
        assert_eq!(e, DstReadError::MissingEnd { records: 2 });
        // Salvaged: both records, no END, and the finding says so.
        let d = read_salvaging(&ok[..ok.len() - 3]).unwrap();
        assert_eq!(
            (d.records.len(), d.has_end, d.record_total()),
            (2, false, 2)
        );
        assert_eq!(d.records, read(&ok).unwrap().records);
        assert!(
            d.header_findings()[0].contains("no END record"),
            "{:?}",
            d.header_findings()
        );
        assert_eq!(read_salvaging(&ok).unwrap(), read(&ok).unwrap());
        // Salvaged, a cut inside a record keeps the whole one before it
        // and counts the two bytes left over.
        let d = read_salvaging(&ok[..ok.len() - 4]).unwrap();
        assert_eq!(
            (d.records.len(), d.truncated_bytes, d.has_end),
            (1, 2, false)
        );
        assert_eq!(d.records[0], read(&ok).unwrap().records[0]);
        assert!(
            d.header_findings()[0].contains("cut inside record 2"),
            "{:?}",
            d.header_findings()
        );
        // Only a file shorter than the header is refused.
        assert_eq!(
            read_salvaging(&ok[..HEADER_LEN - 1]),
            Err(DstReadError::TooShort {
                len: HEADER_LEN - 1
            })
        );
        let d = read_salvaging(&ok[..HEADER_LEN]).unwrap();
        assert_eq!((d.records.len(), d.has_end), (0, false));
        // A record without its fixed bits.
        let mut bad = ok.clone();
        bad[HEADER_LEN + 2] = 0x00;
        assert!(matches!(
            read(&bad),
            Err(DstReadError::BadRecord { index: 0, .. })
        ));
        // Header garbage: not fields, wrong first field, non-numeric number.
        let mut g = ok.clone();
        g[..12].copy_from_slice(b"hello world!");
        let e = read(&g).unwrap_err().to_string();
        assert!(
            e.starts_with("DST header at byte 0: expected a field"),
            "{e}"
        );
        let mut g = header(&["ST:      1\r"]);
        g.extend(hex("0000f3"));
        assert!(
            read(&g)
                .unwrap_err()
                .to_string()
                .contains("must start with `LA:`")
        );
        let mut g = header(&["LA:x\r", "ST:   abc\r"]);
        g.extend(hex("0000f3"));
        assert!(
            read(&g)
                .unwrap_err()
                .to_string()
                .contains("field ST is not a number")
        );
        let mut g = header(&["LA:x\r", "CO:\u{7f}\r"]);
        g.extend(hex("0000f3"));
        assert!(read(&g).is_err());
        // A blank header is tolerated.
        let mut blank = vec![b' '; HEADER_LEN];
        blank.extend(hex("0000f3"));
        assert_eq!(read(&blank).unwrap().header, DstHeader::default());
    }

    #[test]
    fn trims_swing_toward_the_centre_at_the_hoop_edge() {
        // A trim 0.1 mm inside the right edge of a 100 mm hoop: the standard
        // ±0.2 mm swing would leave the hoop, so it swings inward.
        let ev = [
            NeedleEvent::stitch(49.9, 0.0),
            NeedleEvent::stitch(49.9, 1.0),
            NeedleEvent::trim(49.9, 1.0),
        ];
        let out = export(
            &ev,
            Format::Dst,
            &ExportConfig {
                placement: Placement::Origin {
                    x_mm: 0.0,
                    y_mm: 0.0,
                },
                ..Default::default()
            },
        )
        .unwrap();
        let d = read(&out.bytes).unwrap();
        let mut x = 0;
        let mut max_x = 0;
        for r in &d.records {
            x += r.dx;
            max_x = max_x.max(x);
        }
        assert_eq!(max_x, 499);
        assert_eq!(d.needle_events(3).last().unwrap().kind, NeedleKind::Trim);
    }

    #[test]
    fn a_frame_driven_out_and_back_by_jumps_is_measured_and_leaves_the_hoop() {
        // A 5 mm square, then 13 jump records of 115 units out to the right
        // (149.5 mm) and 13 back, then two stitches: the frame travels
        // 149.5 mm from the start though no event of its own is there (the
        // jump run starts and ends at the same point).
        let rec = |dx, dy, command| DstRecord { dx, dy, command };
        let mut records = vec![
            rec(50, 0, DstCommand::Stitch),
            rec(0, 50, DstCommand::Stitch),
            rec(-50, 0, DstCommand::Stitch),
            rec(0, -50, DstCommand::Stitch),
        ];
        records.extend((0..13).map(|_| rec(115, 0, DstCommand::Jump)));
        records.extend((0..13).map(|_| rec(-115, 0, DstCommand::Jump)));
        records.push(rec(50, 0, DstCommand::Stitch));
        records.push(rec(0, 50, DstCommand::Stitch));
        let design = DstDesign {
            header: DstHeader::default(),
            records,
            trailing_bytes: 0,
            has_end: true,
            truncated_bytes: 0,
            header_problems: Vec::new(),
        };
        assert_eq!(design.travel_bounds(), Some([0, 0, 1495, 50]));
        let limits = MachineLimits::default(); // a 100 × 100 mm hoop
        let mut r = safety::report(&design.machine_events(3), &limits, 3);
        // The events alone see the square.
        assert_eq!(r.design_size_mm, (5.0, 5.0));
        safety::include_travel(&mut r, design.travel_bounds().unwrap(), &limits);
        assert_eq!(r.bounds_mm, [0.0, 0.0, 149.5, 5.0]);
        assert_eq!(r.design_size_mm, (149.5, 5.0));
        assert!(!r.fits_hoop);
        let outside: Vec<_> = r
            .violations
            .iter()
            .filter(|v| matches!(v, safety::Violation::OutsideHoop { .. }))
            .collect();
        assert_eq!(outside.len(), 1, "{:?}", r.violations);
        // Travel inside the hoop changes nothing, and judging twice keeps
        // one verdict.
        let mut inside = safety::report(&design.machine_events(3), &limits, 3);
        safety::include_travel(&mut inside, [0, 0, 50, 50], &limits);
        safety::include_travel(&mut inside, [0, 0, 50, 50], &limits);
        assert!(inside.fits_hoop);
        assert_eq!(inside.design_size_mm, (5.0, 5.0));
    }

    #[test]
    fn salvaging_reads_the_records_under_any_header_and_lists_its_faults() {
        // Two +1 mm stitches (05 00 03, notes §1.4) and END.
        let body = hex("050003 050003 0000f3");
        let with = |h: Vec<u8>| {
            let mut f = h;
            f.extend(&body);
            f
        };
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (
                with(header(&["LA:x\r", "CO:abc\r"])),
                "field CO is not a number",
            ),
            (
                with(header(&["LA:x\r", "ST:99999999999999999999999\r"])),
                "field ST is too large",
            ),
            (with(header(&["la:x\r"])), "must start with `LA:`"),
            (
                with(header(&["ST:      3\r", "LA:y\r"])),
                "must start with `LA:`",
            ),
            (with(vec![0xFF; HEADER_LEN]), "expected a field"),
        ];
        for (file, fault) in &cases {
            assert!(read(file).is_err(), "{fault}: the strict reader refuses");
            let d = read_salvaging(file).unwrap();
            assert_eq!(d.records.len(), 2, "{fault}");
            assert!(d.records.iter().all(|r| (r.dx, r.dy) == (10, 0)));
            assert!(d.has_end);
            assert_eq!(d.header_problems.len(), 1, "{:?}", d.header_problems);
            assert!(
                d.header_problems[0].contains(fault),
                "{:?}",
                d.header_problems
            );
        }
        // The fields that could be read are kept: the label after `ST:`,
        // and ST itself.
        let d = read_salvaging(&cases[3].0).unwrap();
        assert_eq!(
            (d.header.label.as_deref(), d.header.st),
            (Some("y"), Some(3))
        );
        assert_eq!(read_salvaging(&cases[0].0).unwrap().header.co, None);
    }

    #[test]
    fn header_numbers_parse_with_signs_and_spaces() {
        assert_eq!(parse_number("+   10"), Ok(10));
        assert_eq!(parse_number("-  250"), Ok(-250));
        assert_eq!(parse_number("      4"), Ok(4));
        assert!(parse_number("1x").is_err());
        assert!(parse_number("-").is_err());
        assert!(parse_number("").is_err());
    }
}
