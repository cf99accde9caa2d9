//! Spherical Video V2 metadata in MP4 files: the `st3d` and `sv3d` boxes that YouTube,
//! VLC, ffmpeg and the 360° players read to show an equirectangular video as a sphere
//! (Google's "Spherical Video V2" RFC; docs/video.md says what hemicam writes).
//!
//! ffmpeg encodes the video; [`inject_mp4`] then adds, inside the video track's sample
//! entry (`moov/trak/mdia/minf/stbl/stsd/avc1`, or `hvc1`, `vp09`, `av01` …):
//! - `st3d` (stereo mode 0: monoscopic);
//! - `sv3d` with `svhd` (who wrote it), `proj/prhd` (no pose change) and `proj/equi`
//!   with the projection bounds: the fractions of the full 360° × 180° sphere the image
//!   leaves out at the top, bottom, left and right (0.32 fixed point). A HEM panorama
//!   covers 360° × the rig's vertical field, so its bounds leave out the bottom of the
//!   sphere, below the rig's lowest elevation.
//!
//! Written here rather than through an MP4 crate: the crates that model `sv3d` decode the
//! whole `moov` into their own types and encode it again, while this needs an insertion
//! that keeps every other byte ffmpeg wrote. Only the sizes of the boxes on the path to
//! the sample entry change, and, where `moov` comes before the media data
//! (`-movflags +faststart`), the chunk offsets (`stco`, `co64`) move by the bytes added.
//! An existing `st3d` or `sv3d` is replaced, so injecting twice gives the same file.

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

use crate::IoError;

/// Projection bounds of an equirectangular image: the fractions of the full sphere's
/// height (`top`, `bottom`) and width (`left`, `right`) it leaves out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EquiBounds {
    /// Fraction of the sphere's height above the image.
    pub top: f64,
    /// Fraction of the sphere's height below the image.
    pub bottom: f64,
    /// Fraction of the sphere's width left of the image.
    pub left: f64,
    /// Fraction of the sphere's width right of the image.
    pub right: f64,
}

impl EquiBounds {
    /// The bounds of an image `height` rows tall placed in the full panorama as `gpano`
    /// says (the same placement the stills' GPano XMP gives).
    pub fn from_gpano(gpano: &crate::images::GPano, height: u32) -> Self {
        let full = gpano.full_height.max(1) as f64;
        let below = gpano.full_height.saturating_sub(gpano.top + height) as f64;
        EquiBounds {
            top: gpano.top as f64 / full,
            bottom: below / full,
            left: 0.0,
            right: 0.0,
        }
    }

    fn fixed(x: f64) -> u32 {
        (x.clamp(0.0, 1.0) * 4_294_967_296.0)
            .round()
            .min(u32::MAX as f64) as u32
    }
}

/// The name `svhd` gives as the metadata's source.
const SOURCE: &str = "hemicam";

/// Containers on the path from `moov` to the sample descriptions.
const PATH: [&[u8; 4]; 5] = [b"moov", b"trak", b"mdia", b"minf", b"stbl"];

/// Adds the spherical boxes for `bounds` to the video track of the MP4 (or MOV) at
/// `path`, rewriting it in place through a temporary file beside it.
pub fn inject_mp4(path: &Path, bounds: EquiBounds) -> Result<(), IoError> {
    let file_err = |source| IoError::File {
        path: path.to_path_buf(),
        source,
    };
    let format = |message: String| IoError::Format {
        path: path.to_path_buf(),
        message,
    };
    let mut file = std::fs::File::open(path).map_err(file_err)?;
    let len = file.metadata().map_err(file_err)?.len();
    // The top-level boxes: (kind, start, size).
    let mut top = Vec::new();
    let mut at = 0u64;
    while at < len {
        file.seek(SeekFrom::Start(at)).map_err(file_err)?;
        let mut head = [0u8; 16];
        let n = read_up_to(&mut file, &mut head).map_err(file_err)?;
        if n < 8 {
            return Err(format(format!("truncated box header at byte {at}")));
        }
        let kind: [u8; 4] = head[4..8].try_into().expect("4 bytes");
        let size = match u32::from_be_bytes(head[0..4].try_into().expect("4 bytes")) {
            0 => len - at,
            1 if n == 16 => u64::from_be_bytes(head[8..16].try_into().expect("8 bytes")),
            1 => return Err(format(format!("truncated box header at byte {at}"))),
            s => s as u64,
        };
        if size < 8 || at + size > len {
            return Err(format(format!(
                "box {} at byte {at} has size {size}, past the end of the file ({len} bytes)",
                String::from_utf8_lossy(&kind)
            )));
        }
        top.push((kind, at, size));
        at += size;
    }
    let Some(&(_, moov_at, moov_size)) = top.iter().find(|b| &b.0 == b"moov") else {
        return Err(format(
            "no moov box: not an MP4 file ffmpeg finished".into(),
        ));
    };
    let mut moov = vec![0u8; moov_size as usize];
    file.seek(SeekFrom::Start(moov_at)).map_err(file_err)?;
    file.read_exact(&mut moov).map_err(file_err)?;
    // Sizes first without the offset shift, to learn how much moov grows, then again
    // with the chunk offsets behind moov moved by that much.
    let grown = rewrite(&moov, 0, &bounds, moov_at).map_err(format)?;
    let delta = grown.len() as i64 - moov.len() as i64;
    let media_after = top.iter().any(|b| &b.0 == b"mdat" && b.1 > moov_at);
    let moov_new = if media_after && delta != 0 {
        rewrite(&moov, delta, &bounds, moov_at).map_err(format)?
    } else {
        grown
    };
    let tmp = path.with_extension("sv3d-tmp");
    let result = (|| -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        for &(kind, start, size) in &top {
            if &kind == b"moov" {
                out.write_all(&moov_new)?;
            } else {
                file.seek(SeekFrom::Start(start))?;
                std::io::copy(&mut (&mut file).take(size), &mut out)?;
            }
        }
        out.into_inner().map_err(|e| e.into_error())?.sync_all()
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(file_err(e));
    }
    std::fs::rename(&tmp, path).map_err(file_err)
}

fn read_up_to(file: &mut std::fs::File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match file.read(&mut buf[got..])? {
            0 => break,
            n => got += n,
        }
    }
    Ok(got)
}

/// One box inside a buffer: its kind, where its header starts, the header's length and
/// where it ends.
struct Child {
    kind: [u8; 4],
    start: usize,
    body: usize,
    end: usize,
}

fn children(buf: &[u8], from: usize, base: u64) -> Result<Vec<Child>, String> {
    let mut out = Vec::new();
    let mut at = from;
    while at + 8 <= buf.len() {
        let size = u32::from_be_bytes(buf[at..at + 4].try_into().expect("4 bytes")) as usize;
        let kind: [u8; 4] = buf[at + 4..at + 8].try_into().expect("4 bytes");
        let (size, head) = match size {
            0 => (buf.len() - at, 8),
            1 if at + 16 <= buf.len() => (
                u64::from_be_bytes(buf[at + 8..at + 16].try_into().expect("8 bytes")) as usize,
                16,
            ),
            s => (s, 8),
        };
        if size < head || at + size > buf.len() {
            return Err(format!(
                "box {} at byte {} overruns its parent",
                String::from_utf8_lossy(&kind),
                base + at as u64
            ));
        }
        out.push(Child {
            kind,
            start: at,
            body: at + head,
            end: at + size,
        });
        at += size;
    }
    Ok(out)
}

/// A box of `kind` around `payload` (32-bit size).
fn boxed(kind: &[u8; 4], payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 8);
    out.extend_from_slice(&((payload.len() + 8) as u32).to_be_bytes());
    out.extend_from_slice(kind);
    out.extend_from_slice(payload);
    out
}

/// A full box (version 0, flags 0).
fn full_box(kind: &[u8; 4], payload: &[u8]) -> Vec<u8> {
    let mut p = vec![0u8; 4];
    p.extend_from_slice(payload);
    boxed(kind, &p)
}

/// `st3d` then `sv3d` for `bounds`.
fn spherical_boxes(bounds: &EquiBounds) -> Vec<u8> {
    let mut out = full_box(b"st3d", &[0]);
    let mut svhd = SOURCE.as_bytes().to_vec();
    svhd.push(0);
    let prhd = full_box(b"prhd", &[0u8; 12]);
    let mut equi = Vec::new();
    for x in [bounds.top, bounds.bottom, bounds.left, bounds.right] {
        equi.extend_from_slice(&EquiBounds::fixed(x).to_be_bytes());
    }
    let proj = boxed(b"proj", &[prhd, full_box(b"equi", &equi)].concat());
    out.extend(boxed(b"sv3d", &[full_box(b"svhd", &svhd), proj].concat()));
    out
}

/// `moov` (a whole box) with the spherical boxes in its video track and the chunk
/// offsets moved by `delta`.
fn rewrite(moov: &[u8], delta: i64, bounds: &EquiBounds, base: u64) -> Result<Vec<u8>, String> {
    let mut found = 0;
    let out = rewrite_box(
        moov,
        0,
        moov.len(),
        0,
        delta,
        bounds,
        base,
        false,
        &mut found,
    )?;
    if found == 0 {
        return Err("no video track with a visual sample entry in moov".into());
    }
    Ok(out)
}

/// Whether the `trak` body `buf[from..to]` is a video track (its `mdia/hdlr` says `vide`).
fn is_video(buf: &[u8], from: usize, to: usize, base: u64) -> Result<bool, String> {
    for c in children(&buf[..to], from, base)? {
        if &c.kind == b"mdia" {
            for h in children(&buf[..c.end], c.body, base)? {
                // hdlr: version/flags (4), pre_defined (4), handler_type (4).
                if &h.kind == b"hdlr" && h.end >= h.body + 12 {
                    return Ok(&buf[h.body + 8..h.body + 12] == b"vide");
                }
            }
        }
    }
    Ok(false)
}

/// The box `buf[start..end]` at depth `depth` of [`PATH`], rewritten.
#[allow(clippy::too_many_arguments)]
fn rewrite_box(
    buf: &[u8],
    start: usize,
    end: usize,
    depth: usize,
    delta: i64,
    bounds: &EquiBounds,
    base: u64,
    video: bool,
    found: &mut usize,
) -> Result<Vec<u8>, String> {
    let c = &children(&buf[..end], start, base)?[0];
    let kind = c.kind;
    let body = &buf[c.body..c.end];
    let offsets = |entry: usize| -> Result<Vec<u8>, String> {
        // stco / co64: version/flags, count, then the offsets.
        let mut p = body.to_vec();
        let n = u32::from_be_bytes(p[4..8].try_into().map_err(|_| "short stco")?) as usize;
        if p.len() < 8 + n * entry {
            return Err(format!(
                "{} at byte {} is shorter than its {n} entries",
                String::from_utf8_lossy(&kind),
                base + c.start as u64
            ));
        }
        for i in 0..n {
            let at = 8 + i * entry;
            if entry == 4 {
                let v = u32::from_be_bytes(p[at..at + 4].try_into().expect("4")) as i64 + delta;
                let v = u32::try_from(v).map_err(|_| {
                    "a chunk offset no longer fits stco's 32 bits after the insertion".to_string()
                })?;
                p[at..at + 4].copy_from_slice(&v.to_be_bytes());
            } else {
                let v = u64::from_be_bytes(p[at..at + 8].try_into().expect("8")) as i64 + delta;
                p[at..at + 8].copy_from_slice(&(v as u64).to_be_bytes());
            }
        }
        Ok(p)
    };
    let payload = if depth < PATH.len() && &kind == PATH[depth] {
        let video = video || (&kind == b"trak" && is_video(buf, c.body, c.end, base)?);
        let mut p = Vec::with_capacity(body.len() + 200);
        for ch in children(&buf[..c.end], c.body, base)? {
            p.extend(rewrite_box(
                buf,
                ch.start,
                ch.end,
                depth + 1,
                delta,
                bounds,
                base,
                video,
                found,
            )?);
        }
        p
    } else if &kind == b"stco" && depth == PATH.len() && delta != 0 {
        offsets(4)?
    } else if &kind == b"co64" && depth == PATH.len() && delta != 0 {
        offsets(8)?
    } else if &kind == b"stsd" && depth == PATH.len() && video {
        // version/flags, entry_count, then the sample entries.
        if body.len() < 8 {
            return Err("stsd too short".into());
        }
        let mut p = body[..8].to_vec();
        for e in children(&buf[..c.end], c.body + 8, base)? {
            // A visual sample entry: 78 bytes of fields, then its boxes.
            const FIELDS: usize = 78;
            if e.end < e.body + FIELDS {
                p.extend_from_slice(&buf[e.start..e.end]);
                continue;
            }
            let mut entry = buf[e.body..e.body + FIELDS].to_vec();
            let inner = children(&buf[..e.end], e.body + FIELDS, base)?;
            let mut placed = false;
            for (i, b) in inner.iter().enumerate() {
                if &b.kind == b"st3d" || &b.kind == b"sv3d" {
                    continue;
                }
                entry.extend_from_slice(&buf[b.start..b.end]);
                // After the codec's configuration box, before the optional ones.
                if i == 0 {
                    entry.extend(spherical_boxes(bounds));
                    placed = true;
                }
            }
            if !placed {
                entry.extend(spherical_boxes(bounds));
            }
            *found += 1;
            p.extend(boxed(&e.kind, &entry));
        }
        p
    } else {
        return Ok(buf[c.start..c.end].to_vec());
    };
    Ok(boxed(&kind, &payload))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal MP4 with one video track (moov before or after mdat) whose one chunk
    /// offset points at the media bytes.
    fn tiny_mp4(faststart: bool) -> (Vec<u8>, Vec<u8>) {
        let media = b"MEDIA-BYTES".to_vec();
        let mut avc1 = vec![0u8; 78];
        avc1[24..26].copy_from_slice(&64u16.to_be_bytes());
        avc1.extend(boxed(b"avcC", &[1, 2, 3]));
        avc1.extend(boxed(b"pasp", &[0, 0, 0, 1, 0, 0, 0, 1]));
        let stsd = full_box(
            b"stsd",
            &[&1u32.to_be_bytes()[..], &boxed(b"avc1", &avc1)].concat(),
        );
        let build = |offset: u32| {
            let stco = full_box(
                b"stco",
                &[1u32.to_be_bytes(), offset.to_be_bytes()].concat(),
            );
            let stbl = boxed(b"stbl", &[stsd.clone(), stco].concat());
            let minf = boxed(b"minf", &stbl);
            let mut hdlr = vec![0u8; 4];
            hdlr.extend_from_slice(b"vide");
            hdlr.extend_from_slice(&[0u8; 13]);
            let mdia = boxed(b"mdia", &[full_box(b"hdlr", &hdlr), minf].concat());
            boxed(b"moov", &boxed(b"trak", &mdia))
        };
        let ftyp = boxed(b"ftyp", b"isom\0\0\0\0");
        let mdat = boxed(b"mdat", &media);
        let moov_len = build(0).len();
        let file = if faststart {
            let off = (ftyp.len() + moov_len + 8) as u32;
            [ftyp, build(off), mdat].concat()
        } else {
            let off = (ftyp.len() + 8) as u32;
            [ftyp, mdat, build(off)].concat()
        };
        (file, media)
    }

    /// The chunk offset and the equi bounds of a file, read back by walking its boxes.
    fn read_back(file: &[u8]) -> (u32, Vec<u32>, bool) {
        let find = |buf: &[u8], from: usize, to: usize, kind: &[u8; 4]| {
            children(&buf[..to], from, 0)
                .unwrap()
                .into_iter()
                .find(|c| &c.kind == kind)
                .unwrap_or_else(|| panic!("no {}", String::from_utf8_lossy(kind)))
        };
        let moov = find(file, 0, file.len(), b"moov");
        let trak = find(file, moov.body, moov.end, b"trak");
        let mdia = find(file, trak.body, trak.end, b"mdia");
        let minf = find(file, mdia.body, mdia.end, b"minf");
        let stbl = find(file, minf.body, minf.end, b"stbl");
        let stco = find(file, stbl.body, stbl.end, b"stco");
        let offset = u32::from_be_bytes(file[stco.body + 8..stco.body + 12].try_into().unwrap());
        let stsd = find(file, stbl.body, stbl.end, b"stsd");
        let avc1 = find(file, stsd.body + 8, stsd.end, b"avc1");
        let kids: Vec<[u8; 4]> = children(&file[..avc1.end], avc1.body + 78, 0)
            .unwrap()
            .iter()
            .map(|c| c.kind)
            .collect();
        let ordered = kids == [*b"avcC", *b"st3d", *b"sv3d", *b"pasp"];
        let sv3d = find(file, avc1.body + 78, avc1.end, b"sv3d");
        let proj = find(file, sv3d.body, sv3d.end, b"proj");
        let equi = find(file, proj.body, proj.end, b"equi");
        let b = (0..4)
            .map(|i| {
                let at = equi.body + 4 + 4 * i;
                u32::from_be_bytes(file[at..at + 4].try_into().unwrap())
            })
            .collect();
        (offset, b, ordered)
    }

    #[test]
    fn boxes_land_in_the_sample_entry_and_chunk_offsets_still_find_the_media() {
        for faststart in [false, true] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("v.mp4");
            let (file, media) = tiny_mp4(faststart);
            std::fs::write(&path, &file).unwrap();
            let bounds = EquiBounds {
                top: 0.0,
                bottom: 0.25,
                left: 0.0,
                right: 0.0,
            };
            inject_mp4(&path, bounds).unwrap();
            let once = std::fs::read(&path).unwrap();
            let (offset, b, ordered) = read_back(&once);
            assert!(ordered, "faststart {faststart}");
            assert_eq!(b, vec![0, 1 << 30, 0, 0]);
            let o = offset as usize;
            assert_eq!(
                &once[o..o + media.len()],
                &media[..],
                "faststart {faststart}"
            );
            // Injecting again replaces the boxes: the same bytes.
            inject_mp4(&path, bounds).unwrap();
            assert_eq!(std::fs::read(&path).unwrap(), once);
        }
    }

    #[test]
    fn a_file_without_a_video_track_is_refused_and_left_alone() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.mp4");
        let file = [
            boxed(b"ftyp", b"isom"),
            boxed(b"moov", &boxed(b"mvhd", &[0; 8])),
        ]
        .concat();
        std::fs::write(&path, &file).unwrap();
        let b = EquiBounds {
            top: 0.0,
            bottom: 0.0,
            left: 0.0,
            right: 0.0,
        };
        let e = inject_mp4(&path, b).unwrap_err().to_string();
        assert!(e.contains("x.mp4") && e.contains("no video track"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), file);
        std::fs::write(&path, b"not an mp4 at all").unwrap();
        assert!(inject_mp4(&path, b).is_err());
    }
}
