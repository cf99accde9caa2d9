//! The live server on any bytes sent as one connection: whatever arrives, it answers with
//! HTTP/1.1 responses (HTTP/1.0 to an HTTP/1.0 request) or closes, and never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let answer = hemicam_live::server::answer_raw(data);
    assert!(
        answer.is_empty() || answer.starts_with(b"HTTP/1.1 ") || answer.starts_with(b"HTTP/1.0 "),
        "not an HTTP answer: {:?}",
        String::from_utf8_lossy(&answer[..answer.len().min(64)])
    );
});
