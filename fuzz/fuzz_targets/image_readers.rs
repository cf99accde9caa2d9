//! Every image reader on any bytes, under its size policy: an error or an image within
//! the limits, never a panic or an allocation the header asked for.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    use hemicam_io::images;
    let dir = std::env::temp_dir().join(format!("hemicam-fuzz-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    // The first byte picks the name's extension (readers take the format from it).
    let (ext, bytes) = match data.split_first() {
        Some((b, rest)) => (["png", "jpg", "exr", "hdr"][(*b % 4) as usize], rest),
        None => ("png", data),
    };
    let path = dir.join(format!("input.{ext}"));
    std::fs::write(&path, bytes).unwrap();
    let limit = images::MAX_IMAGE_PIXELS;
    if let Ok(img) = images::read_linear(&path) {
        assert!(img.width as u64 * img.height as u64 <= limit);
    }
    let _ = images::read_rgb8(&path);
    let _ = images::read_gray8(&path);
    let _ = images::read_rgb8_strict(&path);
    let mut buf = Vec::new();
    if images::read_rgb8_into(&path, (64, 48), &mut buf).is_ok() {
        assert_eq!(buf.len(), 64 * 48 * 3);
    }
});
