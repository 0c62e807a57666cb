//! The independent audit, fast subset (the full run: `rail audit --cases 20000`).
//! Zero certified plans may collide or break a limit under dense-time exact geometry.

use rail_audit::CampaignConfig;
use rail_cli::audit_run::run_campaign;
use rail_sets::ArcEnclosure;

fn check(seed: u64, cases: usize, cfg: &CampaignConfig, arc: ArcEnclosure) -> rail_cli::audit_run::AuditReport {
    let r = run_campaign(seed, cases, cfg, &[(1, 0), (2, 0), (4, 0), (1, 3)], arc, None);
    for p in &r.per_partition {
        assert_eq!(
            p.unsound, 0,
            "unsound certificates with {} partitions: cases {:?} (seed {seed})",
            p.partitions, p.unsound_cases
        );
    }
    // The audit is not vacuous: both verdicts occur, and the verifier certifies most safe plans.
    assert!(r.audit_safe > cases / 10 && r.audit_safe < cases, "{r:?}");
    assert!(r.per_partition[0].certified > 0);
    assert!(
        r.per_partition[2].tightness_percent >= r.per_partition[0].tightness_percent,
        "{r:?}"
    );
    r
}

#[test]
fn no_unsound_certificate_taylor() {
    let r = check(11, 500, &CampaignConfig::default(), ArcEnclosure::Taylor);
    assert!(r.per_partition[1].tightness_percent > 80.0, "{r:?}");
}

#[test]
fn no_unsound_certificate_rectangle() {
    check(12, 250, &CampaignConfig::default(), ArcEnclosure::Rectangle);
}

#[test]
fn no_unsound_certificate_moved_base_bang_bang() {
    // The robosuite table-top base, and mostly bang-bang accelerations at a higher bound.
    let cfg = CampaignConfig {
        base_pos: [-0.5, -0.1, 0.912],
        base_wxyz: [0.9238795325112867, 0.0, 0.0, 0.3826834323650898],
        bang_bang_prob: 0.9,
        accel_fraction: 0.3,
        switches_per_step: 1,
        ..CampaignConfig::default()
    };
    check(13, 250, &cfg, ArcEnclosure::Taylor);
}
