//! The rig file reader on any text: an error or a valid rig, never a panic; a rig it
//! accepts writes back to a file it reads again.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(rig) = hemicam_core::rig_file::rig_from_toml(text) {
        let again = hemicam_core::rig_file::rig_to_toml(&rig);
        hemicam_core::rig_file::rig_from_toml(&again).expect("a written rig reads back");
    }
});
