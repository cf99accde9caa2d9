//! What the kernel comparisons of `truth.rs` and `kernels.rs` share.

use hemicam_core::rig::Rig;
use hemicam_sim::perturb::{perturb, Perturbation};
use hemicam_stitch::Kernel;

/// The rig misplaced (0.5°, 0.1 mm) and given strong lens distortion: blocks that slant,
/// curve and cross cell boundaries at other places than on the ideal rig.
pub fn misplaced_and_distorted(ideal: &Rig) -> Rig {
    let mut rig = perturb(
        ideal,
        &Perturbation {
            rot_deg: 0.5,
            mm: 0.1,
            seed: 9,
        },
    );
    for cam in &mut rig.cameras {
        cam.intrinsics.dist.k1 = -0.12;
        cam.intrinsics.dist.k2 = 0.03;
        cam.intrinsics.dist.p1 = 0.001;
    }
    rig
}

/// Seven frames of noise, `width × height` RGB8: every sub-pixel difference shows.
pub fn noise_frames(width: usize, height: usize) -> Vec<Vec<u8>> {
    let mut state = 12345u64;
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

/// Prints which kernels this CPU runs and which it skips.
pub fn report_kernels() {
    let names = |ks: Vec<Kernel>| ks.into_iter().map(Kernel::name).collect::<Vec<_>>();
    let skipped = names(
        Kernel::ALL
            .into_iter()
            .filter(|k| !k.is_available())
            .collect(),
    );
    println!(
        "kernels run: {}; skipped, not on this CPU: {}",
        names(Kernel::available()).join(", "),
        if skipped.is_empty() {
            "none".to_string()
        } else {
            skipped.join(", ")
        }
    );
}

/// Asserts that every kernel this CPU runs gives `want` (the table's taps applied to
/// `frames` over background [7, 8, 9]), bit for bit.
pub fn assert_every_kernel_gives(
    table: &hemicam_stitch::RemapTable,
    frames: &[&[u8]],
    want: &[u8],
    what: &str,
) {
    for kernel in Kernel::available() {
        let mut got = vec![1u8; want.len()];
        table.apply_into_kernel(kernel, frames, [7, 8, 9], &mut got);
        let first = got.iter().zip(want).position(|(a, b)| a != b);
        assert!(
            first.is_none(),
            "{what}: the {} kernel differs from its taps at byte {}",
            kernel.name(),
            first.unwrap_or(0)
        );
    }
}
