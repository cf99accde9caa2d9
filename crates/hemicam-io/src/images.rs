//! Reading and writing images: 8-bit sRGB PNG / JPEG and linear float EXR / HDR.
//!
//! In memory every image is linear radiance ([`Image<Rgb>`]): 8-bit files are decoded
//! from sRGB, float files are taken as they are (negative values, which lossy EXR
//! compression leaves, clamped to 0).

use std::io::Cursor;
use std::path::Path;

use hemicam_core::image::{linear_from_srgb8_table, Image, Rgb};
use image::{DynamicImage, ImageFormat};

use crate::atomic::write_atomic;
use crate::IoError;

fn image_err(path: &Path, message: impl ToString) -> IoError {
    IoError::Image {
        path: path.to_path_buf(),
        message: message.to_string(),
    }
}

/// The most pixels any reader decodes: 2²⁶ ≈ 67 Mpixel (an 11584 × 5792 equirectangular
/// map; 8192 × 8192). The decoded image and its linear copy then take at most about 2 GB.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 26;
/// The largest image file any reader reads (bytes).
pub const MAX_IMAGE_FILE_BYTES: u64 = 1 << 30;

/// Reads an image file whole, refusing one over [`MAX_IMAGE_FILE_BYTES`] before reading.
fn read_image_file(path: &Path) -> Result<Vec<u8>, IoError> {
    let len = std::fs::metadata(path)
        .map_err(|source| IoError::File {
            path: path.to_path_buf(),
            source,
        })?
        .len();
    if len > MAX_IMAGE_FILE_BYTES {
        return Err(image_err(
            path,
            format!(
                "is {} MB; an image file may have at most {} MB",
                len >> 20,
                MAX_IMAGE_FILE_BYTES >> 20
            ),
        ));
    }
    crate::atomic::read(path)
}

/// The one decoding policy of every reader here: the size in the file's header is read
/// first (no pixel memory yet) and checked against `expected` when the caller knows the
/// size (a rig's sensor for frames), else against [`MAX_IMAGE_PIXELS`]; only then is the
/// image decoded, with the decoder's own allocation limit set to that size.
fn decode(
    path: &Path,
    bytes: &[u8],
    format: Option<ImageFormat>,
    expected: Option<(u32, u32)>,
) -> Result<DynamicImage, IoError> {
    let reader = || -> Result<image::ImageReader<Cursor<&[u8]>>, IoError> {
        let mut r = image::ImageReader::new(Cursor::new(bytes));
        match format {
            Some(f) => {
                r.set_format(f);
                Ok(r)
            }
            None => r
                .with_guessed_format()
                .map_err(|e| image_err(path, format!("cannot read: {e}"))),
        }
    };
    let found = reader()?
        .into_dimensions()
        .map_err(|e| image_err(path, format!("cannot decode: {e}")))?;
    check_size(path, found, expected)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(found.0);
    limits.max_image_height = Some(found.1);
    // Four 32-bit channels a pixel (the widest decode), and room for the decoder's rows.
    limits.max_alloc = Some(found.0 as u64 * found.1 as u64 * 16 + (64 << 20));
    let mut r = reader()?;
    r.limits(limits);
    r.decode()
        .map_err(|e| image_err(path, format!("cannot decode: {e}")))
}

/// Checks the size `found` in a header against what the caller expects or the limit.
fn check_size(path: &Path, found: (u32, u32), expected: Option<(u32, u32)>) -> Result<(), IoError> {
    match expected {
        Some(expected) if found != expected => Err(IoError::Size {
            path: path.to_path_buf(),
            found,
            expected,
        }),
        Some(_) => Ok(()),
        None => {
            let pixels = found.0 as u64 * found.1 as u64;
            if pixels > MAX_IMAGE_PIXELS {
                Err(image_err(
                    path,
                    format!(
                        "is {}×{} ({:.0} Mpixel); an image may have at most {} Mpixel",
                        found.0,
                        found.1,
                        pixels as f64 / 1e6,
                        MAX_IMAGE_PIXELS / 1_000_000
                    ),
                ))
            } else {
                Ok(())
            }
        }
    }
}

/// Reads an image file as linear RGB. EXR and HDR are linear already; PNG and JPEG
/// are decoded from sRGB.
pub fn read_linear(path: &Path) -> Result<Image<Rgb>, IoError> {
    let bytes = read_image_file(path)?;
    let format = ImageFormat::from_path(path)
        .or_else(|_| image::guess_format(&bytes))
        .map_err(|_| image_err(path, "unsupported image format (use EXR, HDR, PNG or JPEG)"))?;
    if !matches!(
        format,
        ImageFormat::OpenExr | ImageFormat::Hdr | ImageFormat::Png | ImageFormat::Jpeg
    ) {
        return Err(image_err(
            path,
            format!("unsupported image format {format:?} (use EXR, HDR, PNG or JPEG)"),
        ));
    }
    Ok(linear_from_dynamic(decode(
        path,
        &bytes,
        Some(format),
        None,
    )?))
}

fn linear_from_dynamic(img: DynamicImage) -> Image<Rgb> {
    let (w, h) = (img.width(), img.height());
    match img {
        DynamicImage::ImageRgb32F(_) | DynamicImage::ImageRgba32F(_) => {
            let f = img.into_rgb32f();
            Image {
                width: w,
                height: h,
                data: f
                    .pixels()
                    .map(|p| [p[0].max(0.0), p[1].max(0.0), p[2].max(0.0)])
                    .collect(),
            }
        }
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_)
        | DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_) => {
            let f = img.into_rgb32f();
            let lin = |v: f32| hemicam_core::image::linear_from_srgb(v);
            Image {
                width: w,
                height: h,
                data: f
                    .pixels()
                    .map(|p| [lin(p[0]), lin(p[1]), lin(p[2])])
                    .collect(),
            }
        }
        other => {
            let table = linear_from_srgb8_table();
            let rgb = other.into_rgb8();
            Image {
                width: w,
                height: h,
                data: rgb
                    .pixels()
                    .map(|p| {
                        [
                            table[p[0] as usize],
                            table[p[1] as usize],
                            table[p[2] as usize],
                        ]
                    })
                    .collect(),
            }
        }
    }
}

/// Reads an 8-bit image as RGB bytes, as stored (no colour conversion).
pub fn read_rgb8(path: &Path) -> Result<Image<[u8; 3]>, IoError> {
    let img = decode(path, &read_image_file(path)?, None, None)?;
    let rgb = img.into_rgb8();
    Ok(Image {
        width: rgb.width(),
        height: rgb.height(),
        data: rgb.pixels().map(|p| p.0).collect(),
    })
}

/// Reads an image as 8-bit grey (luma of the stored values).
pub fn read_gray8(path: &Path) -> Result<Image<u8>, IoError> {
    let img = decode(path, &read_image_file(path)?, None, None)?;
    let g = img.into_luma8();
    Ok(Image {
        width: g.width(),
        height: g.height(),
        data: g.into_raw(),
    })
}

/// PNG bytes of linear radiance: exposure-free clamp to 0…1, then sRGB.
pub fn png_from_linear(img: &Image<Rgb>) -> Result<Vec<u8>, String> {
    crate::plot::png_from_rgb(&img.srgb8_interleaved(), img.width, img.height)
}

/// Writes linear radiance as an 8-bit sRGB PNG, atomically.
pub fn write_png(path: &Path, img: &Image<Rgb>) -> Result<(), IoError> {
    let png = png_from_linear(img).map_err(|e| image_err(path, e))?;
    write_atomic(path, &png)
}

/// Writes 8-bit RGB as PNG, atomically.
pub fn write_png_rgb8(path: &Path, img: &Image<[u8; 3]>) -> Result<(), IoError> {
    let bytes: Vec<u8> = img.data.iter().flatten().copied().collect();
    let png =
        crate::plot::png_from_rgb(&bytes, img.width, img.height).map_err(|e| image_err(path, e))?;
    write_atomic(path, &png)
}

/// Writes 8-bit RGBA (straight alpha) as PNG, atomically.
pub fn write_png_rgba8(path: &Path, img: &Image<[u8; 4]>) -> Result<(), IoError> {
    let bytes: Vec<u8> = img.data.iter().flatten().copied().collect();
    let png = crate::plot::png_from_rgba(&bytes, img.width, img.height)
        .map_err(|e| image_err(path, e))?;
    write_atomic(path, &png)
}

/// EXR bytes of linear RGB (32-bit float).
pub fn exr_from_linear(img: &Image<Rgb>) -> Result<Vec<u8>, String> {
    let flat: Vec<f32> = img.data.iter().flatten().copied().collect();
    let buf =
        image::Rgb32FImage::from_raw(img.width, img.height, flat).ok_or("image size mismatch")?;
    let mut out = Cursor::new(Vec::new());
    DynamicImage::ImageRgb32F(buf)
        .write_to(&mut out, ImageFormat::OpenExr)
        .map_err(|e| e.to_string())?;
    Ok(out.into_inner())
}

/// Writes linear RGB as a float EXR, atomically.
pub fn write_exr(path: &Path, img: &Image<Rgb>) -> Result<(), IoError> {
    let bytes = exr_from_linear(img).map_err(|e| image_err(path, e))?;
    write_atomic(path, &bytes)
}

/// Writes a one-channel float map (α) as a grey float EXR, atomically.
pub fn write_exr_gray(path: &Path, img: &Image<f32>) -> Result<(), IoError> {
    write_exr(path, &img.map(|v| [v, v, v]))
}

/// Reads a grey float EXR (its first channel).
pub fn read_exr_gray(path: &Path) -> Result<Image<f32>, IoError> {
    Ok(read_linear(path)?.map(|c| c[0]))
}

/// A grid of images, each scaled down by an integer `shrink` (box filter), `cols` per
/// row, on a dark background: for looking at the seven views at once.
pub fn contact_sheet(images: &[&Image<Rgb>], cols: usize, shrink: u32) -> Image<Rgb> {
    let shrink = shrink.max(1);
    let cell_w = images.iter().map(|i| i.width / shrink).max().unwrap_or(1);
    let cell_h = images.iter().map(|i| i.height / shrink).max().unwrap_or(1);
    let rows = images.len().div_ceil(cols.max(1));
    let mut out = Image::filled(cell_w * cols as u32, cell_h * rows as u32, [0.02f32; 3]);
    for (n, img) in images.iter().enumerate() {
        let (ox, oy) = ((n % cols) as u32 * cell_w, (n / cols) as u32 * cell_h);
        for y in 0..img.height / shrink {
            for x in 0..img.width / shrink {
                let mut acc = [0.0f32; 3];
                for dy in 0..shrink {
                    for dx in 0..shrink {
                        let c = img.get(x * shrink + dx, y * shrink + dy);
                        for k in 0..3 {
                            acc[k] += c[k];
                        }
                    }
                }
                let inv = 1.0 / (shrink * shrink) as f32;
                out.set(ox + x, oy + y, [acc[0] * inv, acc[1] * inv, acc[2] * inv]);
            }
        }
    }
    out
}

/// An 8-bit RGB PNG whose header claims `width`×`height`, with an empty zlib stream for
/// its pixels (73 bytes): the input of the tests and fuzz seeds of the size policy.
#[doc(hidden)]
pub fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let chunk = |kind: &[u8; 4], data: &[u8]| {
        let mut c = (data.len() as u32).to_be_bytes().to_vec();
        let body: Vec<u8> = kind.iter().chain(data).copied().collect();
        c.extend(&body);
        c.extend(crc32fast::hash(&body).to_be_bytes());
        c
    };
    let mut ihdr = width.to_be_bytes().to_vec();
    ihdr.extend(height.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    let mut png = b"\x89PNG\r\n\x1a\n".to_vec();
    png.extend(chunk(b"IHDR", &ihdr));
    png.extend(chunk(
        b"IDAT",
        &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
    ));
    png.extend(chunk(b"IEND", &[]));
    png
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_reader_refuses_a_header_over_the_limit_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.png");
        std::fs::write(&path, png_claiming(100_000, 100_000)).unwrap();
        let errors = [
            read_linear(&path).err().map(|e| e.to_string()),
            read_rgb8(&path).err().map(|e| e.to_string()),
            read_gray8(&path).err().map(|e| e.to_string()),
            read_rgb8_strict(&path).err().map(|e| e.to_string()),
            read_exr_gray(&path).err().map(|e| e.to_string()),
        ];
        for e in errors {
            let e = e.expect("a huge image was decoded");
            assert!(
                e.contains("huge.png") && e.contains("100000×100000") && e.contains("at most 67"),
                "{e}"
            );
        }
        // A frame of known size is checked against that size, whatever the limit.
        let mut buf = Vec::new();
        std::fs::write(&path, png_claiming(641, 480)).unwrap();
        let e = read_rgb8_into(&path, (640, 480), &mut buf)
            .unwrap_err()
            .to_string();
        assert!(e.contains("641×480") && e.contains("640×480"), "{e}");
        assert_eq!(buf.capacity(), 0);
    }

    #[test]
    fn exr_and_png_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let img = Image {
            width: 3,
            height: 2,
            data: vec![
                [0.0, 0.5, 1.0],
                [2.0, 3.5, 0.25],
                [0.1, 0.2, 0.3],
                [1.0; 3],
                [0.0; 3],
                [7.0, 8.0, 9.0],
            ],
        };
        let p = dir.path().join("a.exr");
        write_exr(&p, &img).unwrap();
        assert_eq!(read_linear(&p).unwrap(), img);
        let p = dir.path().join("a.png");
        write_png(&p, &img).unwrap();
        let back = read_linear(&p).unwrap();
        for (a, b) in back.data.iter().zip(&img.data) {
            for k in 0..3 {
                assert!((a[k] - b[k].min(1.0)).abs() < 0.01, "{a:?} vs {b:?}");
            }
        }
        let e = read_linear(&dir.path().join("missing.exr"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.exr"));
        std::fs::write(dir.path().join("bad.png"), b"not a png").unwrap();
        let e = read_linear(&dir.path().join("bad.png"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.png") && e.contains("decode"), "{e}");
    }
}

/// Where an equirectangular image sits in the full sphere, for the XMP "GPano"
/// metadata that 360° viewers and photo sites read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GPano {
    /// Width of the whole 360° × 180° panorama.
    pub full_width: u32,
    /// Height of the whole panorama (half its width).
    pub full_height: u32,
    /// Rows above the image in the whole panorama (0 when it starts at the zenith).
    pub top: u32,
}

/// JPEG bytes of 8-bit RGB at `quality`, with GPano XMP when given.
pub fn jpeg_from_rgb8(
    img: &Image<[u8; 3]>,
    quality: u8,
    gpano: Option<GPano>,
) -> Result<Vec<u8>, String> {
    let bytes: Vec<u8> = img.data.iter().flatten().copied().collect();
    jpeg_from_rgb8_bytes(&bytes, img.width, img.height, quality, false, gpano)
}

/// JPEG bytes of interleaved 8-bit RGB, `subsample`d 4:2:0 (video frames, the live
/// stream) or 4:4:4, with GPano XMP when given.
pub fn jpeg_from_rgb8_bytes(
    bytes: &[u8],
    width: u32,
    height: u32,
    quality: u8,
    subsample: bool,
    gpano: Option<GPano>,
) -> Result<Vec<u8>, String> {
    if width > u16::MAX as u32 || height > u16::MAX as u32 {
        return Err(format!(
            "{width}×{height} is larger than JPEG allows (65535)"
        ));
    }
    let mut out = Vec::with_capacity(bytes.len() / 8);
    let mut enc = jpeg_encoder::Encoder::new(&mut out, quality);
    if subsample {
        enc.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
    }
    if let Some(g) = gpano {
        let xmp = format!(
            concat!(
                "<?xpacket begin=\"\u{feff}\" id=\"W5M0MpCehiHzreSzNTczkc9d\"?>",
                "<x:xmpmeta xmlns:x=\"adobe:ns:meta/\"><rdf:RDF xmlns:rdf=\"http://www.w3.org/1999/02/22-rdf-syntax-ns#\">",
                "<rdf:Description rdf:about=\"\" xmlns:GPano=\"http://ns.google.com/photos/1.0/panorama/\">",
                "<GPano:UsePanoramaViewer>True</GPano:UsePanoramaViewer>",
                "<GPano:ProjectionType>equirectangular</GPano:ProjectionType>",
                "<GPano:FullPanoWidthPixels>{}</GPano:FullPanoWidthPixels>",
                "<GPano:FullPanoHeightPixels>{}</GPano:FullPanoHeightPixels>",
                "<GPano:CroppedAreaImageWidthPixels>{}</GPano:CroppedAreaImageWidthPixels>",
                "<GPano:CroppedAreaImageHeightPixels>{}</GPano:CroppedAreaImageHeightPixels>",
                "<GPano:CroppedAreaLeftPixels>0</GPano:CroppedAreaLeftPixels>",
                "<GPano:CroppedAreaTopPixels>{}</GPano:CroppedAreaTopPixels>",
                "<GPano:InitialViewHeadingDegrees>180</GPano:InitialViewHeadingDegrees>",
                "</rdf:Description></rdf:RDF></x:xmpmeta><?xpacket end=\"w\"?>"
            ),
            g.full_width, g.full_height, width, height, g.top
        );
        let mut payload = b"http://ns.adobe.com/xap/1.0/\0".to_vec();
        payload.extend_from_slice(xmp.as_bytes());
        if payload.len() + 2 > 0xFFFF {
            return Err("XMP too large for one APP1 segment".into());
        }
        enc.add_app_segment(1, &payload)
            .map_err(|e| e.to_string())?;
    }
    enc.encode(
        bytes,
        width as u16,
        height as u16,
        jpeg_encoder::ColorType::Rgb,
    )
    .map_err(|e| e.to_string())?;
    Ok(out)
}

/// PNG bytes of interleaved 8-bit RGB with fast compression: for video frames, where
/// encoding time matters more than size.
pub fn png_fast_from_rgb8_bytes(bytes: &[u8], width: u32, height: u32) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(bytes.len() / 2);
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        // The fastest deflate and the Sub filter: a fraction of the default's time,
        // files hardly larger on camera images.
        enc.set_compression(png::Compression::Fastest);
        enc.set_filter(png::Filter::Sub);
        let mut w = enc.write_header().map_err(|e| e.to_string())?;
        w.write_image_data(bytes).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Writes 8-bit RGB by the file's extension: PNG, JPEG (with GPano XMP when given) or
/// EXR (decoded from sRGB to linear), atomically.
pub fn write_rgb8_by_extension(
    path: &Path,
    img: &Image<[u8; 3]>,
    gpano: Option<GPano>,
) -> Result<(), IoError> {
    let ext = crate::extension_lowercase(path);
    match ext.as_str() {
        "png" => write_png_rgb8(path, img),
        "jpg" | "jpeg" => {
            let bytes = jpeg_from_rgb8(img, 92, gpano).map_err(|e| image_err(path, e))?;
            write_atomic(path, &bytes)
        }
        "exr" => {
            let t = linear_from_srgb8_table();
            write_exr(
                path,
                &img.map(|c| [t[c[0] as usize], t[c[1] as usize], t[c[2] as usize]]),
            )
        }
        other => Err(image_err(
            path,
            format!("unsupported output format {other:?} (use .png, .jpg or .exr)"),
        )),
    }
}

/// Reads an 8-bit RGB image of `expected` size (width, height) as interleaved bytes into
/// `buf` (reusing its memory), as [`read_rgb8_strict`] does but faster for PNG (the
/// frames of video sequences). The size in the file's header is checked before any
/// pixel memory is allocated, so a header that claims a huge image costs nothing.
pub fn read_rgb8_into(path: &Path, expected: (u32, u32), buf: &mut Vec<u8>) -> Result<(), IoError> {
    let bytes = read_image_file(path)?;
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        let img = rgb8_strict_from(path, &bytes, Some(expected))?;
        buf.clear();
        buf.extend(img.data.iter().flatten());
        return Ok(());
    }
    let mut dec = png::Decoder::new(std::io::Cursor::new(&bytes[..]));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| image_err(path, format!("cannot decode: {e}")))?;
    let info = reader.info();
    check_size(path, (info.width, info.height), Some(expected))?;
    let (color, depth) = reader.output_color_type();
    if color != png::ColorType::Rgb || depth != png::BitDepth::Eight {
        return Err(image_err(
            path,
            format!(
                "has {} channel(s) of {} bits, expected 3 channels of 8 bits (RGB)",
                color.samples(),
                depth as u8
            ),
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| image_err(path, "image too large"))?;
    buf.resize(size, 0);
    let info = reader
        .next_frame(buf)
        .map_err(|e| image_err(path, format!("cannot decode: {e}")))?;
    buf.truncate(info.buffer_size());
    Ok(())
}

/// Reads an 8-bit RGB image, refusing other channel counts and depths (a grey or RGBA
/// frame in an RGB pipeline is a mistake to report, not to convert silently).
pub fn read_rgb8_strict(path: &Path) -> Result<Image<[u8; 3]>, IoError> {
    rgb8_strict_from(path, &read_image_file(path)?, None)
}

/// [`read_rgb8_strict`] of the bytes already read from `path`.
fn rgb8_strict_from(
    path: &Path,
    bytes: &[u8],
    expected: Option<(u32, u32)>,
) -> Result<Image<[u8; 3]>, IoError> {
    match decode(path, bytes, None, expected)? {
        DynamicImage::ImageRgb8(rgb) => Ok(Image {
            width: rgb.width(),
            height: rgb.height(),
            data: rgb.pixels().map(|p| p.0).collect(),
        }),
        other => Err(image_err(
            path,
            format!(
                "has {} channel(s) of {} bits, expected 3 channels of 8 bits (RGB)",
                other.color().channel_count(),
                other.color().bits_per_pixel() / other.color().channel_count() as u16
            ),
        )),
    }
}

/// The exposure series under `dir` (`0.5/cam0.png …`: one folder per relative
/// exposure): (exposure, folder), sorted by exposure.
pub fn exposure_series(dir: &Path) -> Result<Vec<(f64, std::path::PathBuf)>, IoError> {
    let bad = |path: &Path, message: String| IoError::Format {
        path: path.to_path_buf(),
        message,
    };
    let file = |source| IoError::File {
        path: dir.to_path_buf(),
        source,
    };
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(file)? {
        let path = e.map_err(file)?.path();
        if !path.is_dir() {
            continue;
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let t: f64 = name.parse().map_err(|_| {
            bad(dir, format!("the folders of an exposure series are named by their relative exposure (0.5, 0.25, 2), not {name:?}"))
        })?;
        if !(t.is_finite() && t > 0.0) {
            return Err(bad(&path, format!("exposure {name} must be positive")));
        }
        v.push((t, path));
    }
    if v.is_empty() {
        return Err(bad(dir, "no exposure folders (0.5/cam0.png …)".into()));
    }
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(v)
}
