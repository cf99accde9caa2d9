//! The scene file reader on any text: an error or a scene, never a panic. Environment
//! maps are not read (the image readers have their own target).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = hemicam_sim::scene::scene_from_toml(text, |_| Err("not read while fuzzing".into()));
});
