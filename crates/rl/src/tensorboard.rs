//! A minimal TensorBoard event-file writer: scalar summaries only.
//!
//! Format (TensorFlow's `core/lib/io/record_writer.cc` and `core/util/event.proto`): each record is
//!
//! ```text
//! u64 length (little endian) | u32 masked_crc32c(length bytes) | data | u32 masked_crc32c(data)
//! ```
//!
//! with `masked(c) = ((c >> 15) | (c << 17)) + 0xa282ead8`, and `data` a serialized `Event`:
//! `wall_time` (field 1, double), `step` (2, int64), `file_version` (3, string) or `summary`
//! (5, message `Summary { repeated Value value = 1; }`, `Value { string tag = 1; float simple_value = 2; }`).

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::Result;
use crate::error::io;

/// CRC32C masked as TFRecord does.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let c = crc32c::crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// Frame `data` as one TFRecord.
pub fn tfrecord(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(field: u32, wire: u32, out: &mut Vec<u8>) {
    varint(((field << 3) | wire) as u64, out);
}

fn bytes_field(field: u32, b: &[u8], out: &mut Vec<u8>) {
    key(field, 2, out);
    varint(b.len() as u64, out);
    out.extend_from_slice(b);
}

/// An `Event` proto with `wall_time`, `step` and either a `file_version` or scalar summary values.
pub fn encode_event(
    wall_time: f64,
    step: i64,
    file_version: Option<&str>,
    scalars: &[(&str, f32)],
) -> Vec<u8> {
    let mut out = Vec::new();
    key(1, 1, &mut out);
    out.extend_from_slice(&wall_time.to_le_bytes());
    if step != 0 {
        // proto3: a zero step is omitted, as TensorFlow's writer does.
        key(2, 0, &mut out);
        varint(step as u64, &mut out);
    }
    if let Some(v) = file_version {
        bytes_field(3, v.as_bytes(), &mut out);
    }
    if !scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, val) in scalars {
            let mut value = Vec::new();
            bytes_field(1, tag.as_bytes(), &mut value);
            key(2, 5, &mut value);
            value.extend_from_slice(&val.to_le_bytes());
            bytes_field(1, &value, &mut summary);
        }
        bytes_field(5, &summary, &mut out);
    }
    out
}

/// Writes `events.out.tfevents.<secs>.wary` files readable by TensorBoard.
pub struct EventWriter {
    file: File,
    path: PathBuf,
}

impl EventWriter {
    /// A new event file in `dir` (created if missing), starting with the `brain.Event:2` version
    /// record.
    pub fn create(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let mut n = 0;
        let path = loop {
            let p = dir.join(format!("events.out.tfevents.{}.wary.{n}", now.as_secs()));
            if !p.exists() {
                break p;
            }
            n += 1;
        };
        let file = File::create(&path).map_err(io(&path))?;
        let mut w = Self { file, path };
        let rec = tfrecord(&encode_event(
            now.as_secs_f64(),
            0,
            Some("brain.Event:2"),
            &[],
        ));
        w.file.write_all(&rec).map_err(io(&w.path))?;
        Ok(w)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Append scalar summaries for `step` and flush.
    pub fn scalars(&mut self, step: i64, scalars: &[(&str, f32)]) -> Result<()> {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs_f64();
        let rec = tfrecord(&encode_event(now, step, None, scalars));
        self.file.write_all(&rec).map_err(io(&self.path))?;
        self.file.flush().map_err(io(&self.path))
    }
}
