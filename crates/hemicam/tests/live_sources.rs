//! Live cameras from a source file: seven ffmpeg test-pattern senders on loopback
//! (H.264 in MPEG-TS over udp://), one started late, one with its clock offset, one killed
//! mid-run; their frames grouped by capture time (docs/video.md).

mod common;
use common::*;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A sender that is killed when dropped.
struct Sender(Child);

impl Drop for Sender {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `ffmpeg -re` sending a 160 × 120, 30 fps test pattern for `seconds` to `port`;
/// `wall` stamps each frame with the wall clock (Unix time) as its timestamp, `offset`
/// shifts the stream's own timestamps by that many seconds.
fn sender(port: u16, seconds: u32, wall: bool, offset: Option<f64>) -> Sender {
    let mut c = Command::new("ffmpeg");
    // `-t` limits the input: as an output option it would cut a wall-clock stream whose
    // first timestamp is already past it.
    c.args(["-hide_banner", "-nostdin", "-loglevel", "error", "-re"])
        .args(["-t", &seconds.to_string()])
        .args(["-f", "lavfi", "-i", "testsrc=size=160x120:rate=30"]);
    if wall {
        // In 90 kHz ticks: lavfi's own 1/30 s time base would round every sender onto
        // one shared grid of instants.
        c.args(["-vf", "settb=1/90000,setpts=RTCTIME/(1000000*TB)"]);
    }
    if let Some(o) = offset {
        c.args(["-output_ts_offset", &o.to_string()]);
    }
    // H.264, as IP cameras send, with the timestamps kept to the tick (MPEG-2 video
    // would round them to its frame rate).
    c.args([
        "-c:v",
        "libx264",
        "-preset",
        "ultrafast",
        "-tune",
        "zerolatency",
        "-enc_time_base",
        "1/90000",
        // A key frame each second, so a receiver that joins late starts within one.
        "-g",
        "30",
        "-muxdelay",
        "0",
        "-muxpreload",
        "0",
    ])
    .args([
        "-f",
        "mpegts",
        &format!("udp://127.0.0.1:{port}?pkt_size=1316"),
    ])
    .stdin(Stdio::null())
    .stdout(Stdio::null())
    .stderr(Stdio::null());
    Sender(c.spawn().expect("ffmpeg starts"))
}

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn have_ffmpeg() -> bool {
    Command::new("ffmpeg").arg("-version").output().is_ok()
}

/// A prototype rig with 160 × 120 cameras (the same fields of view).
fn small_rig(d: &Path) {
    ok(&hemicam(
        &[
            "rig",
            "--sensor",
            "160x120",
            "--pixel-pitch-um",
            "29.6",
            "--out",
            "small.toml",
        ],
        d,
    ));
}

/// sources.toml for seven udp:// inputs on `ports`; `cam5` keeps its own clock.
fn sources(d: &Path, ports: &[u16], timeout_s: f64) {
    let mut t = format!("version = 1\nclock = \"wall\"\ntimeout_s = {timeout_s}\n");
    for (k, p) in ports.iter().enumerate() {
        t.push_str(&format!(
            "\n[[camera]]\nname = \"cam{k}\"\ninput = \"udp://127.0.0.1:{p}?fifo_size=100000&overrun_nonfatal=1\"\n"
        ));
        if k == 5 {
            t.push_str("clock = \"stream\"\n");
        }
    }
    std::fs::write(d.join("sources.toml"), t).unwrap();
}

fn ports() -> Vec<u16> {
    (0..7).map(|_| free_port()).collect()
}

fn cam(stats: &serde_json::Value, k: usize) -> &serde_json::Value {
    &stats["sync"]["cameras"][k]
}

/// A folder with the small rig and a source file of seven udp:// inputs (3 s timeout),
/// and their ports; `None` without ffmpeg.
fn setup() -> Option<(tempfile::TempDir, Vec<u16>)> {
    if !have_ffmpeg() {
        eprintln!("ffmpeg not installed: skipped (.ci/run installs it)");
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    small_rig(dir.path());
    let ports = ports();
    sources(dir.path(), &ports, 3.0);
    Some((dir, ports))
}

#[test]
fn serve_groups_seven_loopback_senders_and_survives_a_lost_camera() {
    let Some((dir, ports)) = setup() else { return };
    let d = dir.path();
    let server = serve(
        &[
            "--rig",
            "small.toml",
            "--source",
            "sources.toml",
            "--stream-width",
            "0",
        ]
        .into_iter()
        .chain(["--on-camera-loss", "black"])
        .collect::<Vec<_>>(),
        d,
    );
    let mut senders: Vec<Option<Sender>> = Vec::new();
    let mut cam5_start = 0.0;
    for (k, &p) in ports.iter().enumerate().take(6) {
        // cam5 runs on its own clock, which reads 500 s when it starts.
        if k == 5 {
            cam5_start = unix_now();
        }
        senders.push(Some(sender(p, 60, k != 5, (k == 5).then_some(500.0))));
    }
    // cam6 starts 1.5 s late.
    std::thread::sleep(Duration::from_millis(1500));
    senders.push(Some(sender(ports[6], 60, true, None)));
    let stats = |_: ()| {
        let (status, head, body) = http(server.addr, "GET", "/api/stats", None);
        assert_eq!(status, 200, "{head}");
        serde_json::from_slice::<serde_json::Value>(&body).unwrap()
    };
    let until = |what: &str, f: &dyn Fn(&serde_json::Value) -> bool| {
        let t = Instant::now();
        loop {
            let s = stats(());
            if f(&s) {
                return s;
            }
            assert!(t.elapsed() < Duration::from_secs(40), "{what}: {s:#}");
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    let before = until("every camera live for 90 instants", &|s| {
        (0..7).all(|k| cam(s, k)["state"] == "live" && cam(s, k)["used"].as_u64() > Some(90))
    });
    let tol = before["sync"]["tolerance_ms"].as_f64().unwrap();
    assert!((tol - (500.0 / 30.0 + 5.0)).abs() < 1e-6, "{tol}");
    for k in 0..7 {
        let c = cam(&before, k);
        let (used, out) = (
            c["used"].as_u64().unwrap(),
            c["out_of_sync"].as_u64().unwrap(),
        );
        // Unlocked 30 fps cameras: each frame nearest the reference's is at most half
        // a period away.
        assert!(c["skew_ms_mean"].as_f64().unwrap() < 17.5, "cam{k}: {c}");
        assert!(out * 10 < used, "cam{k} out of sync too often: {c}");
        // A camera about half a period from the reference repeats a frame (and drops
        // one) whenever its timestamps' jitter of a few ms on this loaded machine
        // carries a frame past the tolerance: rarely, never as a rule.
        assert!(c["repeats"].as_u64().unwrap() * 5 < used, "cam{k}: {c}");
    }
    // The own clock was mapped onto this machine's: its 500 s was the sender's start.
    // That start is ffmpeg's, some time after it was spawned: on a loaded 2-core
    // machine up to 1.2 s later (measured), so the offset may exceed the spawn time by
    // that much; an unmapped clock would be 500 s off.
    let off = cam(&before, 5)["clock_offset_s"].as_f64().unwrap();
    let want = cam5_start - 500.0;
    assert!(
        (off - want) > -0.5 && (off - want) < 2.0,
        "cam5 clock offset {off}, want {want} (up to 2 s later: ffmpeg's start)"
    );
    // The late camera was black until its first frame.
    assert!(
        cam(&before, 6)["missing"].as_u64().unwrap() > 10,
        "{}",
        cam(&before, 6)
    );
    // Glass to glass: from the senders' wall-clock capture stamps to publication.
    let lat = before["latency_ms_mean"].as_f64().unwrap();
    assert!(lat > 0.0 && lat < 1000.0, "latency {lat} ms");
    let transport = before["sync"]["transport_ms"].as_f64().unwrap();
    assert!(
        transport > 0.0 && transport < lat,
        "transport {transport} ms"
    );
    eprintln!(
        "glass to glass on loopback: mean {lat:.1} ms, p95 {:.1} ms, of which the senders' and ffmpeg's transport {transport:.1} ms; skew per camera (ms): {:?}",
        before["latency_ms_p95"].as_f64().unwrap(),
        (0..7).map(|k| (cam(&before, k)["skew_ms_mean"].as_f64().unwrap() * 10.0).round() / 10.0).collect::<Vec<_>>()
    );

    // cam3's sender dies: after the timeout its cell goes black and the others go on.
    senders[3] = None;
    let lost = until("cam3 lost", &|s| cam(s, 3)["state"] == "lost");
    let later = until("panoramas after the loss", &|s| {
        s["frames"].as_u64() > Some(lost["frames"].as_u64().unwrap() + 30)
    });
    assert_eq!(cam(&later, 3)["state"], "lost");
    assert!(cam(&later, 3)["missing"].as_u64() > cam(&lost, 3)["missing"].as_u64());
    for k in [0, 1, 2, 4, 5, 6] {
        assert_eq!(cam(&later, k)["state"], "live", "cam{k}");
    }
    // It comes back when its sender does.
    senders[3] = Some(sender(ports[3], 60, true, None));
    until("cam3 back", &|s| cam(s, 3)["state"] == "live");
}

#[test]
fn a_camera_that_stops_ends_the_run_with_its_name_not_a_hang() {
    let Some((dir, ports)) = setup() else { return };
    let d = dir.path();
    let run = {
        let d = d.to_path_buf();
        std::thread::spawn(move || {
            let t = Instant::now();
            let args = ["stitch", "--rig", "small.toml", "--video", "sources.toml"];
            let o = hemicam(
                &args
                    .into_iter()
                    .chain(["--width", "720", "--out", "live.mp4"])
                    .collect::<Vec<_>>(),
                &d,
            );
            (o, t.elapsed())
        })
    };
    std::thread::sleep(Duration::from_millis(300));
    // Six senders for 12 s; cam4's for 4 s only.
    let senders: Vec<Sender> = ports
        .iter()
        .enumerate()
        .map(|(k, &p)| sender(p, if k == 4 { 4 } else { 12 }, k != 5, None))
        .collect();
    let (o, took) = run.join().unwrap();
    drop(senders);
    fails_last(&o, &["sources.toml", "cam4", "no frame for"]);
    // cam4 stops after 4 s and is given up 3 s later, before the others end.
    assert!(took < Duration::from_secs(11), "took {took:?}");
    // The panoramas before the loss are a complete video.
    let probe = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-show_entries",
            "stream=nb_read_frames",
        ])
        .args(["-of", "csv=p=0", "live.mp4"])
        .current_dir(d)
        .output()
        .unwrap();
    let n: u64 = String::from_utf8_lossy(&probe.stdout)
        .trim()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(n > 30, "{n} frames kept");
}

#[test]
fn bad_source_files_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    small_rig(d);
    let cams = |skip: usize, extra: &str| {
        let mut t = String::from("version = 1\n");
        for k in 0..7 {
            if k != skip {
                t.push_str(&format!(
                    "[[camera]]\nname = \"cam{k}\"\ninput = \"udp://127.0.0.1:9\"\n"
                ));
            }
        }
        t + extra
    };
    let cases: Vec<(String, Vec<&str>)> = vec![
        (cams(3, ""), vec!["s.toml", "cam3", "needs an input"]),
        (
            cams(9, "[[camera]]\nname = \"cam9\"\ninput = \"x\"\n"),
            vec!["s.toml", "cam9", "not in the rig"],
        ),
        (
            cams(9, "").replace("version = 1", "version = 7"),
            vec!["s.toml", "version = 7"],
        ),
        (
            cams(9, "").replace("version = 1", "version = 1\ntolerance_ms = -3"),
            vec!["s.toml", "tolerance_ms"],
        ),
        (
            cams(9, "").replace(
                "input = \"udp://127.0.0.1:9\"",
                "input = \"udp://127.0.0.1:9\"\nsize = \"big\"",
            ),
            vec!["s.toml", "size", "WIDTHxHEIGHT"],
        ),
        (
            cams(9, "").replace("version = 1", "version = 1\nspeed = 3"),
            vec!["s.toml", "speed"],
        ),
        ("version = 1\n".into(), vec!["s.toml", "no [[camera]]"]),
        (
            std::fs::read_to_string(d.join("small.toml")).unwrap(),
            vec!["s.toml", "rig file", "folder"],
        ),
    ];
    for (text, needles) in cases {
        std::fs::write(d.join("s.toml"), &text).unwrap();
        let o = hemicam(
            &[
                "stitch",
                "--rig",
                "small.toml",
                "--video",
                "s.toml",
                "--out",
                "o.mp4",
            ],
            d,
        );
        fails(&o, &needles);
        assert!(!d.join("o.mp4").exists());
    }
}

/// An ffmpeg listening for a pushed stream at `url` (`-listen 1` for RTMP, listener
/// mode for SRT) and copying it into `out`.
fn listener(url: &str, input_format: &str, out: &Path) -> Child {
    Command::new("ffmpeg")
        .args(["-hide_banner", "-nostdin", "-loglevel", "error"])
        .args(if input_format == "flv" {
            &["-listen", "1", "-f", "flv"][..]
        } else {
            &["-f", "mpegts"][..]
        })
        .args(["-i", url, "-c", "copy", "-y"])
        .arg(out)
        .stdin(Stdio::null())
        .spawn()
        .expect("ffmpeg starts")
}

/// Frames and size of the first video stream of `file`, by ffprobe.
fn probe_frames(file: &Path) -> (u64, String) {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames"])
        .args([
            "-show_entries",
            "stream=nb_read_frames,width,height",
            "-of",
            "csv=p=0",
        ])
        .arg(file)
        .output()
        .unwrap();
    // MPEG-TS lists the stream under its program too: the first line is enough.
    let text = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or_default()
        .to_string();
    let f: Vec<&str> = text.split(',').collect();
    assert_eq!(f.len(), 3, "ffprobe: {text:?}");
    (f[2].parse().unwrap(), format!("{}x{}", f[0], f[1]))
}

fn wait_exit(c: &mut Child, what: &str) {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(20) {
        if c.try_wait().unwrap().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = c.kill();
    panic!("{what} did not end");
}

#[test]
fn streams_push_to_rtmp_and_srt_servers() {
    if !have_ffmpeg() {
        eprintln!("ffmpeg not installed: skipped (.ci/run installs it)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    small_rig(d);
    // stitch --video … --out rtmp://: every panorama reaches the server.
    let port = free_port();
    let url = format!("rtmp://127.0.0.1:{port}/live/hem");
    let mut server = listener(&url, "flv", &d.join("got.flv"));
    std::thread::sleep(Duration::from_millis(700));
    let o = hemicam(
        &[
            "stitch",
            "--rig",
            "small.toml",
            "--video",
            "sim:lobby",
            "--max-frames",
            "30",
            "--out",
            &url,
        ],
        d,
    );
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    // Live pacing may pass over a frame the simulator was late for; every one pushed
    // arrives.
    let pushed: u64 = err
        .lines()
        .find_map(|l| l.split_once(" frames pushed to rtmp://"))
        .map(|(n, _)| n.trim().parse().unwrap())
        .unwrap_or_else(|| panic!("{err}"));
    assert!(pushed >= 20, "{err}");
    wait_exit(&mut server, "the RTMP server");
    let (frames, size) = probe_frames(&d.join("got.flv"));
    assert_eq!(frames, pushed, "frames the RTMP server got");
    // The panorama's own size, as stitch announced it ("stitching … → URL (W×H)").
    let announced = err
        .lines()
        .find(|l| l.starts_with("stitching"))
        .and_then(|l| l.rsplit_once('(')?.1.split_once(')'))
        .map(|(s, _)| s.replace('×', "x"))
        .expect("the stitch line");
    assert_eq!(size, announced);

    // serve --out srt://: the streamed panorama, as the viewer gets it.
    let port = free_port();
    let mut server = listener(
        &format!("srt://127.0.0.1:{port}?mode=listener"),
        "mpegts",
        &d.join("got.ts"),
    );
    std::thread::sleep(Duration::from_millis(700));
    let o = hemicam(
        &[
            "serve",
            "--rig",
            "small.toml",
            "--addr",
            "127.0.0.1:0",
            "--max-frames",
            "40",
            "--stream-width",
            "256",
            "--out",
            &format!("srt://127.0.0.1:{port}"),
        ],
        d,
    );
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    let pushed: u64 = err
        .lines()
        .find_map(|l| l.split_once(" frames pushed to srt://"))
        .and_then(|(n, _)| n.rsplit(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    assert!(pushed >= 30, "{err}");
    wait_exit(&mut server, "the SRT server");
    let (frames, size) = probe_frames(&d.join("got.ts"));
    // SRT is live: the listener's copy may miss the few frames in flight when the
    // connection opens or closes (4 of 40 here), never more.
    assert!(
        frames <= pushed && frames + 6 >= pushed,
        "the SRT server got {frames} of {pushed} frames"
    );
    assert!(size.starts_with("256x"), "{size}");

    // A scheme nothing pushes to is refused in one line.
    let o = hemicam(
        &[
            "serve",
            "--rig",
            "small.toml",
            "--addr",
            "127.0.0.1:0",
            "--max-frames",
            "2",
            "--out",
            "ftp://x/y",
        ],
        d,
    );
    fails_last(&o, &["ftp://x/y", "rtmp://", "srt://"]);
}
