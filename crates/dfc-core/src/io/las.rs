//! LAS and LAZ (ASPRS LiDAR exchange format; LAZ is its LASzip-compressed form), read through the
//! [`las`] crate (with its pure-Rust `laz` decoder).
//!
//! LAS stores integers that the header's scale and offset turn into survey coordinates (UTM
//! eastings of hundreds of kilometres, northings of thousands): the crate returns them as f64
//! and [`PointCloud::from_f64`] keeps them exact, relative to an origin near the first point.
//! Colours (point formats 2, 3, 5, 7, 8, 10) are 16-bit in the standard and become 8-bit here
//! (rounded `value / 257`); files whose channels never exceed 255 are taken to hold 8-bit values
//! already (a common writer's habit, read the same way by `CloudCompare`), and colours that are
//! all zero (a colour format with no colour recorded) are dropped. Intensity, classification and
//! the other attributes are not kept.

use std::io::Cursor;
use std::path::Path;

use las::{PointDataBuilder, Reader};

use crate::cloud::{PointCloud, Rgb};
use crate::error::{Error, Result};

/// Points decoded per batch: bounds the memory a header's point count can claim before the data
/// proves it.
const BATCH: u64 = 1 << 16;

/// Parses a LAS or LAZ file held in memory (the reader takes ownership of the bytes).
///
/// # Errors
/// [`Error::Format`] naming `path` if the header or the points cannot be decoded (not a LAS
/// file, an unsupported version, corrupt compressed data), or if the header declares more
/// points than an uncompressed file holds.
pub fn parse_las(bytes: Vec<u8>, path: &Path) -> Result<PointCloud> {
    let fmt = |e: las::Error| Error::format(path, format!("cannot read LAS/LAZ ({e})"));
    // Where the point records start: `offset to point data`, bytes 96..100 of every LAS version's
    // header (u32, little-endian).
    let data_start = bytes.get(96..100).and_then(|b| b.try_into().ok()).map_or(0, u32::from_le_bytes);
    let len = (bytes.len() as u64).saturating_sub(u64::from(data_start));
    check_laz_chunk_table(&bytes, data_start, path)?;
    check_laszip_items(&bytes, path)?;
    let mut reader = Reader::new(Cursor::new(bytes)).map_err(fmt)?;
    let header = reader.header();
    let declared = header.number_of_points();
    let record = u64::from(header.point_format().len()).max(1);
    let compressed = header.point_format().is_compressed;
    if !compressed && declared.saturating_mul(record) > len {
        return Err(Error::format(
            path,
            format!("LAS header declares {declared} points but the file holds {}", len / record),
        ));
    }
    let has_color = header.point_format().has_color;
    // For LAZ the count is only believed as far as the data goes (one batch ahead).
    let capacity = usize::try_from(if compressed { declared.min(BATCH) } else { declared }).unwrap_or(0);
    let mut points = Vec::with_capacity(capacity);
    let mut colors16: Vec<[u16; 3]> = Vec::with_capacity(if has_color { capacity } else { 0 });
    let mut batch = PointDataBuilder::new().for_header(header).build();
    loop {
        let n = reader.fill_points(BATCH, &mut batch).map_err(fmt)?;
        if n == 0 {
            break;
        }
        points.extend(batch.x().zip(batch.y()).zip(batch.z()).map(|((x, y), z)| [x, y, z]));
        if let Some(rgb) = batch.rgb() {
            colors16.extend(rgb.map(|(r, g, b)| [r, g, b]));
        }
    }
    let colors = eight_bit(&colors16);
    Ok(PointCloud::from_f64(&points, None).with_colors(colors))
}

/// LAS colours (16-bit) as 8-bit ones: `None` if there are none or all are zero; taken as they
/// are if no channel exceeds 255; else rounded `value / 257` (65535 -> 255).
fn eight_bit(colors: &[[u16; 3]]) -> Option<Vec<Rgb>> {
    let max = colors.iter().flatten().copied().max()?;
    if max == 0 {
        return None;
    }
    let scale = |v: u16| -> u8 { if max <= 255 { v as u8 } else { ((u32::from(v) * 2 + 257) / 514) as u8 } };
    Some(colors.iter().map(|c| c.map(scale)).collect())
}

/// Whether the header marks the points as LASzip-compressed: bit 7 of the point data format,
/// byte 104 of the header.
fn laszip_compressed(bytes: &[u8]) -> bool {
    bytes.get(104).is_some_and(|&f| f & 0x80 != 0)
}

/// Checks the chunk count of a LAZ file's chunk table against the file's size before the `laz`
/// crate allocates a table of that many entries (a corrupt count of 4 billion asks for 68 GB and
/// aborts the process; found by fuzzing, `fuzz/corpus/las/crash-c4d938c3...`). Every chunk holds
/// at least one compressed byte, so there are at most as many chunks as bytes. Where the table
/// is looked for, as `laz` looks: the i64 at the start of the point data is its offset, or, if
/// the writer could not go back to fill it in, the last 8 bytes of the file are. A table the
/// crate will not find or cannot read is left to its own error.
///
/// # Errors
/// [`Error::Format`] naming `path` for a chunk count larger than the file.
fn check_laz_chunk_table(bytes: &[u8], data_start: u32, path: &Path) -> Result<()> {
    let compressed = laszip_compressed(bytes);
    let i64_at = |at: usize| -> Option<i64> {
        Some(i64::from_le_bytes(bytes.get(at..at.checked_add(8)?)?.try_into().ok()?))
    };
    let start = data_start as usize;
    if !compressed {
        return Ok(());
    }
    let Some(mut table) = i64_at(start) else { return Ok(()) };
    if table <= i64::from(data_start) {
        match bytes.len().checked_sub(8).and_then(i64_at) {
            Some(at_end) if at_end > i64::from(data_start) => table = at_end,
            _ => return Ok(()),
        }
    }
    let Some(count) = usize::try_from(table)
        .ok()
        .and_then(|t| bytes.get(t.checked_add(4)?..t.checked_add(8)?))
        .and_then(|b| b.try_into().ok())
        .map(u32::from_le_bytes)
    else {
        return Ok(());
    };
    if count as usize > bytes.len() {
        return Err(Error::format(
            path,
            format!(
                "LAZ chunk table declares {count} chunks, more than the file's {} bytes can hold",
                bytes.len()
            ),
        ));
    }
    Ok(())
}

/// Checks that a LAZ file's `LASzip` record lists at least one compressed item before the `laz`
/// crate builds its decompressor from them: with none it panics (`laz` 0.13,
/// `laszip/details.rs`, an `expect`, in release builds too; found by fuzzing,
/// `fuzz/corpus/las/crash-b91501cd...`). The record is the variable-length record with user id
/// `laszip encoded` and record id 22204 in the header's list (header size: bytes 94..96; count
/// of records: bytes 100..104; each record: a 54-byte header, then its data, whose item count is
/// the u16 at byte 32). A file without the record is left to the crate's own error.
///
/// # Errors
/// [`Error::Format`] naming `path` for a `LASzip` record that lists no items.
fn check_laszip_items(bytes: &[u8], path: &Path) -> Result<()> {
    if !laszip_compressed(bytes) {
        return Ok(());
    }
    let u16_at =
        |at: usize| -> Option<u16> { Some(u16::from_le_bytes(bytes.get(at..at + 2)?.try_into().ok()?)) };
    let u32_at =
        |at: usize| -> Option<u32> { Some(u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?)) };
    let (Some(header_size), Some(records)) = (u16_at(94), u32_at(100)) else { return Ok(()) };
    let mut at = usize::from(header_size);
    for _ in 0..records {
        let (Some(user_id), Some(record_id), Some(length)) =
            (bytes.get(at + 2..at + 18), u16_at(at + 18), u16_at(at + 20))
        else {
            return Ok(());
        };
        let data = at + 54;
        if user_id.starts_with(b"laszip encoded") && record_id == 22204 {
            return match u16_at(data + 32) {
                Some(0) => {
                    Err(Error::format(path, "corrupt LAZ: its LASzip record lists no compressed items"))
                }
                _ => Ok(()),
            };
        }
        at = data + usize::from(length);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use las::point::Format;
    use las::{Builder, Color, Point, Transform, Vector, Writer};

    use super::*;

    /// Survey-scale points (UTM-like, metres) with 16-bit colours.
    fn survey_points() -> Vec<([f64; 3], [u16; 3])> {
        (0..500)
            .map(|i| {
                let f = f64::from(i);
                let p = [455_000.0 + 0.137 * f, 5_430_000.0 + (f * 0.05).sin() * 40.0, 250.0 + 0.001 * f];
                (p, [(i * 131 % 65536) as u16, 65535, (i * 7) as u16])
            })
            .collect()
    }

    /// A file written by the `las` crate's own writer: point format 2 (with colour), scale
    /// 0.001 m, offset near the points, compressed (LAZ) or not.
    fn written_by_las(compressed: bool) -> Vec<u8> {
        let mut builder = Builder::from((1, 2));
        let mut format = Format::new(2).unwrap();
        format.is_compressed = compressed;
        builder.point_format = format;
        builder.transforms = Vector {
            x: Transform { scale: 0.001, offset: 455_000.0 },
            y: Transform { scale: 0.001, offset: 5_430_000.0 },
            z: Transform { scale: 0.001, offset: 0.0 },
        };
        let header = builder.into_header().unwrap();
        let mut writer = Writer::new(Cursor::new(Vec::new()), header).unwrap();
        for (p, c) in survey_points() {
            let point = Point {
                x: p[0],
                y: p[1],
                z: p[2],
                color: Some(Color { red: c[0], green: c[1], blue: c[2] }),
                ..Point::default()
            };
            writer.write_point(point).unwrap();
        }
        writer.into_inner().unwrap().into_inner()
    }

    #[test]
    fn a_laszip_record_without_items_is_an_error_not_a_panic() {
        let mut laz = written_by_las(true);
        let header_size = usize::from(u16::from_le_bytes(laz[94..96].try_into().unwrap()));
        let records = u32::from_le_bytes(laz[100..104].try_into().unwrap());
        let mut at = header_size;
        let mut found = false;
        for _ in 0..records {
            let record_id = u16::from_le_bytes(laz[at + 18..at + 20].try_into().unwrap());
            let length = usize::from(u16::from_le_bytes(laz[at + 20..at + 22].try_into().unwrap()));
            if &laz[at + 2..at + 16] == b"laszip encoded" && record_id == 22204 {
                laz[at + 54 + 32..at + 54 + 34].copy_from_slice(&0u16.to_le_bytes());
                found = true;
                break;
            }
            at += 54 + length;
        }
        assert!(found, "the writer's LAZ has a LASzip record");
        let e = parse_las(laz, Path::new("items.laz")).unwrap_err().to_string();
        assert!(e.contains("items.laz") && e.contains("lists no compressed items"), "{e}");
    }

    #[test]
    fn las_and_laz_from_the_las_writer_keep_survey_coordinates() {
        for compressed in [false, true] {
            let name = if compressed { "w.laz" } else { "w.las" };
            let c = parse_las(written_by_las(compressed), Path::new(name)).unwrap();
            let want = survey_points();
            assert_eq!(c.len(), want.len(), "{name}");
            // The origin is the first point in whole metres; f32 alone would be 0.5 m off here.
            assert_eq!(c.origin_m, [455_000.0, 5_430_000.0, 250.0], "{name}");
            for (got, (p, _)) in c.coordinates_m().zip(&want) {
                for k in 0..3 {
                    // The file holds millimetres: the writer rounds to them.
                    assert!((got[k] - p[k]).abs() < 0.5e-3 + 1e-6, "{name}: {got:?} vs {p:?}");
                }
            }
            let colors = c.colors.unwrap();
            for (got, (_, c16)) in colors.iter().zip(&want) {
                assert_eq!(*got, c16.map(|v| ((f64::from(v) / 257.0).round()) as u8), "{name}");
            }
        }
    }

    #[test]
    fn eight_bit_colours() {
        assert_eq!(eight_bit(&[]), None);
        assert_eq!(eight_bit(&[[0, 0, 0]; 4]), None);
        assert_eq!(eight_bit(&[[0, 128, 255], [1, 2, 3]]), Some(vec![[0, 128, 255], [1, 2, 3]]));
        assert_eq!(eight_bit(&[[65535, 257 * 7, 128], [256, 0, 0]]), Some(vec![[255, 7, 0], [1, 0, 0]]));
    }

    #[test]
    fn garbage_and_truncation_are_format_errors() {
        let good = written_by_las(false);
        let msg = |bytes: Vec<u8>| match parse_las(bytes, Path::new("bad.las")) {
            Err(e @ Error::Format { .. }) => e.to_string(),
            other => panic!("expected a format error, got {other:?}"),
        };
        assert!(msg(b"not a las file at all".to_vec()).contains("cannot read LAS/LAZ"));
        let m = msg(good[..good.len() - 100].to_vec());
        assert!(m.contains("declares 500 points but the file holds 496") && m.ends_with("bad.las"), "{m}");
        let laz = written_by_las(true);
        let m = msg(laz[..laz.len() / 2].to_vec());
        assert!(m.contains("cannot read LAS/LAZ"), "{m}");
        // Issue 14, fuzzing: a chunk count of 4 billion is refused before the table is allocated.
        let start = u32::from_le_bytes(laz[96..100].try_into().unwrap()) as usize;
        let table = i64::from_le_bytes(laz[start..start + 8].try_into().unwrap()) as usize;
        let mut huge = laz.clone();
        huge[table + 4..table + 8].copy_from_slice(&u32::MAX.to_le_bytes());
        let m = msg(huge);
        assert!(m.contains("LAZ chunk table declares 4294967295 chunks"), "{m}");
        let crash = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../fuzz/corpus/las/crash-c4d938c38ff8ea5766229a604401106555322513"
        ))
        .unwrap();
        assert!(msg(crash).contains("LAZ chunk table declares"));
    }

    mod fuzz {
        use proptest::prelude::*;

        use super::*;

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(64))]
            #[test]
            fn never_panics_on_mutations(
                compressed in any::<bool>(),
                edits in proptest::collection::vec((0usize..400, any::<u8>()), 0..6),
                cut in any::<usize>(),
            ) {
                let mut b = written_by_las(compressed);
                for (i, v) in edits {
                    let n = b.len();
                    b[i % n] = v;
                }
                let n = b.len();
                b.truncate(cut % (n + 1));
                let _ = parse_las(b, Path::new("fuzz.las"));
            }
        }
    }
}
