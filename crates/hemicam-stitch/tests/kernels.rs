//! Every remap kernel this CPU runs gives, bit for bit, the bytes of the blocked table's
//! own taps: small enough to run under emulation too (`.ci/cross-aarch64` runs it on
//! aarch64 under qemu, where the portable kernel is the only one and is vectorised with
//! NEON). `truth.rs` has the same comparison on more projections at full size.

mod common;

use hemicam_core::RigSpec;
use hemicam_stitch::{Projection, RemapTable, ViewAngles};

#[test]
fn every_kernel_gives_the_bytes_of_the_taps() {
    let ideal = RigSpec::prototype().build().unwrap();
    let distorted = common::misplaced_and_distorted(&ideal);
    let projections = [
        Projection::equirect(1200, 20f64.to_radians()),
        Projection::Perspective {
            width: 320,
            height: 240,
            hfov: 90f64.to_radians(),
            view: ViewAngles {
                yaw: 0.2,
                pitch: 0.6,
                roll: 0.1,
            },
        },
        Projection::pyramid(&ideal),
    ];
    let frames = common::noise_frames(640, 480);
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    common::report_kernels();
    for rig in [&ideal, &distorted] {
        for proj in &projections {
            let mut table = RemapTable::build(rig, proj);
            // Gain tables on all but one camera (both paths of every kernel), with
            // gains above and below one.
            let gains = (0..table.gains().len())
                .map(|k| if k == 2 { 256 } else { 200 + 23 * k as u16 })
                .collect();
            table.set_gains(gains);
            let (w, h) = proj.size();
            let mut want = vec![0u8; (w * h * 3) as usize];
            table.apply_tap_list_into(&table.blocked_taps(), &refs, [7, 8, 9], &mut want);
            common::assert_every_kernel_gives(&table, &refs, &want, &format!("{proj:?}"));
        }
    }
}
