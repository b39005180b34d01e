//! The MP4 file's top-level boxes, read without trusting their sizes: a recording cut off
//! mid-write has a last box that claims more bytes than the file holds, which the `mp4`
//! crate refuses as a whole.

use std::io::{Read, Seek, SeekFrom};

/// One top-level box: its type, where it starts, its header's length and its length as
/// declared (to the end of the file for a box that declares 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TopBox {
    pub kind: [u8; 4],
    pub offset: u64,
    pub header: u64,
    pub size: u64,
    /// Whether the size field is the 64-bit one (header of 16 bytes).
    pub large: bool,
}

impl TopBox {
    /// Where the box's declared end lies past the end of the file.
    pub fn truncated(&self, file_len: u64) -> bool {
        self.offset.saturating_add(self.size) > file_len
    }
}

/// The top-level boxes of a file of `len` bytes, up to the first whose header cannot be
/// read or whose size is impossible (less than its header); `None` when the first box is
/// already not a box (not an MP4 file).
pub(crate) fn top_boxes<R: Read + Seek>(reader: &mut R, len: u64) -> std::io::Result<Vec<TopBox>> {
    let mut boxes = Vec::new();
    let mut offset = 0u64;
    while offset + 8 <= len {
        reader.seek(SeekFrom::Start(offset))?;
        let mut head = [0u8; 8];
        reader.read_exact(&mut head)?;
        let declared = u64::from(u32::from_be_bytes([head[0], head[1], head[2], head[3]]));
        let kind = [head[4], head[5], head[6], head[7]];
        let (size, header, large) = match declared {
            0 => (len - offset, 8, false),
            1 => {
                if offset + 16 > len {
                    break;
                }
                let mut wide = [0u8; 8];
                reader.read_exact(&mut wide)?;
                (u64::from_be_bytes(wide), 16, true)
            }
            s => (s, 8, false),
        };
        if size < header || !kind.iter().all(|c| c.is_ascii_graphic() || *c == b' ') {
            break;
        }
        boxes.push(TopBox {
            kind,
            offset,
            header,
            size,
            large,
        });
        if offset.saturating_add(size) >= len {
            break;
        }
        offset += size;
    }
    Ok(boxes)
}

/// A reader that shows a file as if one box's size field said `size` (a truncated last box
/// made to end at the end of the file).
pub(crate) struct Patched<R> {
    inner: R,
    /// Where the patched bytes start, and the bytes.
    patch: Option<(u64, Vec<u8>)>,
    position: u64,
}

impl<R: Read + Seek> Patched<R> {
    /// `inner` as it is.
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            patch: None,
            position: 0,
        }
    }

    /// `inner` with `top`'s size field reading `size`.
    pub fn with_size(inner: R, top: &TopBox, size: u64) -> Self {
        let patch = if top.large {
            (top.offset + 8, size.to_be_bytes().to_vec())
        } else {
            let small = u32::try_from(size).unwrap_or(u32::MAX);
            (top.offset, small.to_be_bytes().to_vec())
        };
        Self {
            inner,
            patch: Some(patch),
            position: 0,
        }
    }
}

impl<R: Read + Seek> Read for Patched<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if let Some((at, bytes)) = &self.patch {
            let (start, end) = (self.position, self.position + n as u64);
            let (p_start, p_end) = (*at, *at + bytes.len() as u64);
            for pos in start.max(p_start)..end.min(p_end) {
                buf[(pos - start) as usize] = bytes[(pos - p_start) as usize];
            }
        }
        self.position += n as u64;
        Ok(n)
    }
}

impl<R: Read + Seek> Seek for Patched<R> {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.position = self.inner.seek(pos)?;
        Ok(self.position)
    }
}

/// The boxes whose children the `mp4` crate reads in a loop that a child of size 0 (or
/// less than its header) would never leave.
const CONTAINERS: [&[u8; 4]; 13] = [
    b"moov", b"trak", b"mdia", b"minf", b"stbl", b"dinf", b"mvex", b"udta", b"moof", b"traf",
    b"edts", b"ilst", b"mp4a",
];

/// Checks every box inside an index (`moov`'s payload, `data`) down through the boxes the
/// `mp4` crate loops over: each must be at least its header long and end inside its
/// parent. `Err` says which box, where.
pub(crate) fn check_index(data: &[u8], parent: &str) -> Result<(), String> {
    let mut at = 0usize;
    while at < data.len() {
        let rest = &data[at..];
        if rest.len() < 8 {
            return Err(format!(
                "{} stray bytes at the end of `{parent}`",
                rest.len()
            ));
        }
        let declared = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]) as u64;
        let kind = [rest[4], rest[5], rest[6], rest[7]];
        let name = String::from_utf8_lossy(&kind).into_owned();
        // (Size 0, "to the end", is for a file's last box only: inside a box the `mp4`
        // crate would skip 0 bytes and read the same header again.)
        let (size, header) = match declared {
            1 if rest.len() >= 16 => {
                let mut wide = [0u8; 8];
                wide.copy_from_slice(&rest[8..16]);
                (u64::from_be_bytes(wide), 16)
            }
            s => (s, 8),
        };
        if size < header || size > rest.len() as u64 {
            return Err(format!(
                "box `{name}` in `{parent}` claims {size} bytes where {} are left",
                rest.len()
            ));
        }
        let payload = &rest[header as usize..size as usize];
        let inner = format!("{parent}/{name}");
        table_fits(&kind, payload).map_err(|why| format!("box `{inner}` {why}"))?;
        if CONTAINERS.contains(&&kind) {
            // (`mp4a`'s children follow its 28 bytes of fields.)
            let skip = if &kind == b"mp4a" { 28 } else { 0 };
            check_index(payload.get(skip..).unwrap_or_default(), &inner)?;
        } else if &kind == b"meta" {
            // A full box (4 bytes of version and flags) unless `hdlr` follows at once.
            let skip = if payload.get(4..8) == Some(b"hdlr") {
                0
            } else {
                4
            };
            check_index(payload.get(skip..).unwrap_or_default(), &inner)?;
        } else if &kind == b"stsd" {
            // Version, flags and the entry count, then the sample entries.
            check_index(payload.get(8..).unwrap_or_default(), &inner)?;
        }
        at += size as usize;
    }
    Ok(())
}

/// Checks that a table box's entry count fits its payload (version and flags, then the
/// count, then the entries of at least a known size each): the `mp4` crate loops over the
/// count it reads, past the box if need be (a `dref` claiming 16 M entries in 28 bytes
/// kept it seeking for 40 s).
fn table_fits(kind: &[u8; 4], payload: &[u8]) -> Result<(), String> {
    let word = |at: usize| {
        payload
            .get(at..at + 4)
            .map(|b| u64::from(u32::from_be_bytes([b[0], b[1], b[2], b[3]])))
    };
    // (where the count is, where the entries start, the least bytes of an entry)
    let (count_at, entries_at, entry) = match kind {
        b"stts" | b"ctts" | b"co64" => (4, 8, 8),
        b"stss" | b"stco" => (4, 8, 4),
        b"stsc" => (4, 8, 12),
        b"dref" | b"stsd" => (4, 8, 8),
        b"elst" => (4, 8, if payload.first() == Some(&1) { 20 } else { 12 }),
        b"stsz" => {
            // A table of sizes only where the fixed sample size is 0.
            if word(4) != Some(0) {
                return Ok(());
            }
            (8, 12, 4)
        }
        _ => return Ok(()),
    };
    let Some(count) = word(count_at) else {
        return Err(format!(
            "is {} bytes, too short for its entry count",
            payload.len()
        ));
    };
    let room = (payload.len() as u64).saturating_sub(entries_at as u64) / entry;
    if count > room {
        return Err(format!(
            "claims {count} entries where its {} bytes hold at most {room}",
            payload.len()
        ));
    }
    Ok(())
}

/// H.264 NAL units stored with a big-endian length before each (the MP4 sample format),
/// as one Annex-B buffer (a start code before each). `None` where a length runs past the
/// data.
pub(crate) fn length_prefixed_to_annex_b(
    data: &[u8],
    length_size: usize,
    out: &mut Vec<u8>,
) -> Option<()> {
    let mut rest = data;
    while !rest.is_empty() {
        if rest.len() < length_size {
            return None;
        }
        let n = rest[..length_size]
            .iter()
            .fold(0usize, |acc, b| (acc << 8) | usize::from(*b));
        rest = &rest[length_size..];
        if n > rest.len() {
            return None;
        }
        out.extend_from_slice(&[0, 0, 0, 1]);
        out.extend_from_slice(&rest[..n]);
        rest = &rest[n..];
    }
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn boxed(kind: &[u8; 4], payload: &[u8]) -> Vec<u8> {
        let mut b = ((payload.len() + 8) as u32).to_be_bytes().to_vec();
        b.extend_from_slice(kind);
        b.extend_from_slice(payload);
        b
    }

    #[test]
    fn top_boxes_are_listed_and_a_truncated_last_one_is_seen() {
        let mut file = boxed(b"ftyp", b"isom0000");
        let mdat = boxed(b"mdat", &[7; 100]);
        file.extend_from_slice(&mdat[..50]);
        let len = file.len() as u64;
        let boxes = top_boxes(&mut Cursor::new(&file), len).unwrap_or_default();
        assert_eq!(boxes.len(), 2);
        assert_eq!(&boxes[1].kind, b"mdat");
        assert_eq!((boxes[1].offset, boxes[1].size), (16, 108));
        assert!(boxes[1].truncated(len) && !boxes[0].truncated(len));
        // Not a box at all: a nonsense "box" that claims more than the file, nothing after.
        let text = b"hello, this is no video file at all".to_vec();
        let boxes = top_boxes(&mut Cursor::new(&text), text.len() as u64).unwrap_or_default();
        assert_eq!(boxes.len(), 1, "{boxes:?}");
        assert_eq!(&boxes[0].kind, b"o, t");
        let binary = [0u8, 0, 0, 3, 1, 2, 3, 4, 5, 6, 7, 8];
        assert!(
            top_boxes(&mut Cursor::new(&binary), 12)
                .unwrap_or_default()
                .is_empty()
        );
    }

    #[test]
    fn a_patched_reader_shows_the_new_size_and_the_rest_unchanged() {
        let mut file = boxed(b"ftyp", b"isom0000");
        file.extend_from_slice(&boxed(b"mdat", &[7; 100])[..50]);
        let len = file.len() as u64;
        let boxes = top_boxes(&mut Cursor::new(&file), len).unwrap_or_default();
        let mut patched = Patched::with_size(Cursor::new(file.clone()), &boxes[1], 50);
        let mut seen = Vec::new();
        // Read in small pieces so that the patch spans reads.
        let mut piece = [0u8; 3];
        loop {
            let n = patched.read(&mut piece).unwrap_or(0);
            if n == 0 {
                break;
            }
            seen.extend_from_slice(&piece[..n]);
        }
        assert_eq!(&seen[16..20], &50u32.to_be_bytes());
        assert_eq!(&seen[..16], &file[..16]);
        assert_eq!(&seen[20..], &file[20..]);
        assert_eq!(
            Patched::new(Cursor::new(file.clone()))
                .seek(SeekFrom::End(0))
                .ok(),
            Some(len)
        );
    }

    #[test]
    fn an_index_with_a_box_of_size_zero_inside_is_refused() {
        let tkhd = boxed(b"tkhd", &[0; 20]);
        let trak = boxed(b"trak", &tkhd);
        assert!(check_index(&trak, "moov").is_ok());
        // The `mp4` crate would read the same header again and again.
        let mut bad = trak.clone();
        bad[8..12].copy_from_slice(&0u32.to_be_bytes());
        let mut zero_in_trak = boxed(b"trak", &bad[8..]);
        zero_in_trak[8..12].copy_from_slice(&3u32.to_be_bytes());
        let e = check_index(&zero_in_trak, "moov").unwrap_err();
        assert!(e.contains("`tkhd` in `moov/trak` claims 3 bytes"), "{e}");
        let mut zero = trak.clone();
        zero[8..12].copy_from_slice(&0u32.to_be_bytes());
        let e = check_index(&zero, "moov").unwrap_err();
        assert!(e.contains("`tkhd` in `moov/trak` claims 0 bytes"), "{e}");
        let e = check_index(&boxed(b"trak", &tkhd[..10]), "moov").unwrap_err();
        assert!(e.contains("`tkhd` in `moov/trak`"), "{e}");
    }

    #[test]
    fn length_prefixed_units_become_start_coded_and_a_short_one_is_refused() {
        let mut out = Vec::new();
        let data = [0, 0, 0, 2, 0x65, 1, 0, 0, 0, 1, 0x41];
        assert!(length_prefixed_to_annex_b(&data, 4, &mut out).is_some());
        assert_eq!(out, [0, 0, 0, 1, 0x65, 1, 0, 0, 0, 1, 0x41]);
        assert!(length_prefixed_to_annex_b(&[0, 0, 0, 9, 1], 4, &mut Vec::new()).is_none());
    }

    #[test]
    fn a_table_whose_count_its_box_cannot_hold_is_refused() {
        // `dref`: version and flags, an entry count of 16 M, one 12-byte `url ` entry.
        let mut dref = vec![0, 0, 0, 0];
        dref.extend_from_slice(&0x0100_0000u32.to_be_bytes());
        dref.extend_from_slice(&boxed(b"url ", &[0, 0, 0, 1]));
        let index = boxed(b"dinf", &boxed(b"dref", &dref));
        let e = check_index(&index, "moov").unwrap_err();
        assert!(
            e.contains("moov/dinf/dref") && e.contains("claims 16777216 entries"),
            "{e}"
        );
        // The same with its true count passes; so does a fixed-size `stsz` of any count.
        dref[4..8].copy_from_slice(&1u32.to_be_bytes());
        assert_eq!(
            check_index(&boxed(b"dinf", &boxed(b"dref", &dref)), "moov"),
            Ok(())
        );
        let mut stsz = vec![0, 0, 0, 0];
        stsz.extend_from_slice(&1000u32.to_be_bytes());
        stsz.extend_from_slice(&0xFFFF_FFF0u32.to_be_bytes());
        assert_eq!(check_index(&boxed(b"stsz", &stsz), "stbl"), Ok(()));
        stsz[4..8].copy_from_slice(&0u32.to_be_bytes());
        assert!(check_index(&boxed(b"stsz", &stsz), "stbl").is_err());
    }
}
