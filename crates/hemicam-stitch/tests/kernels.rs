//! Every remap kernel this CPU runs gives, bit for bit, the bytes of the blocked table's
//! own taps: small enough to run under emulation too (`.ci/cross-aarch64` runs it on
//! aarch64 under qemu, where the portable kernel is the only one and is vectorised with
//! NEON). `truth.rs` has the same comparison on more projections at full size.

use hemicam_core::RigSpec;
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_stitch::{Kernel, Projection, RemapTable, ViewAngles};

/// Noise frames: every sub-pixel difference shows.
fn noise_frames(width: usize, height: usize) -> Vec<Vec<u8>> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    (0..7)
        .map(|_| {
            (0..width * height * 3)
                .map(|_| {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (state >> 56) as u8
                })
                .collect()
        })
        .collect()
}

#[test]
fn every_kernel_gives_the_bytes_of_the_taps() {
    let ideal = RigSpec::prototype().build().unwrap();
    let mut distorted = perturb(
        &ideal,
        &Perturbation {
            rot_deg: 0.4,
            mm: 0.1,
            seed: 3,
        },
    );
    for cam in &mut distorted.cameras {
        cam.intrinsics.dist.k1 = -0.1;
        cam.intrinsics.dist.k2 = 0.02;
    }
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
    let frames = noise_frames(640, 480);
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    let skipped: Vec<&str> = Kernel::ALL
        .into_iter()
        .filter(|k| !k.is_available())
        .map(Kernel::name)
        .collect();
    println!(
        "kernels run: {}; skipped, not on this CPU: {}",
        Kernel::available()
            .into_iter()
            .map(Kernel::name)
            .collect::<Vec<_>>()
            .join(", "),
        if skipped.is_empty() {
            "none".to_string()
        } else {
            skipped.join(", ")
        }
    );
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
            for kernel in Kernel::available() {
                let mut got = vec![1u8; want.len()];
                table.apply_into_kernel(kernel, &refs, [7, 8, 9], &mut got);
                let first = got.iter().zip(&want).position(|(a, b)| a != b);
                assert!(
                    first.is_none(),
                    "{proj:?}: the {} kernel differs from its taps at byte {}",
                    kernel.name(),
                    first.unwrap_or(0)
                );
            }
        }
    }
}
