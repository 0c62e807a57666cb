//! `rail audit`: the verifier against the independent dense-time audit.

use super::{OrBad, Result};
use crate::cli::AuditArgs;
use crate::{audit_run, output};
use std::process::ExitCode;

pub fn run(
    AuditArgs {
        cases,
        seed,
        partitions,
        refine,
        arc,
        out,
        force,
    }: AuditArgs,
) -> Result<ExitCode> {
    if let Some(out) = &out {
        output::check_out_file("out", out, force).or_bad()?;
    }
    let mut configs: Vec<(usize, usize)> = partitions.iter().map(|&p| (p, 0)).collect();
    configs.push((1, refine));
    // One row of verdicts per case, plus the unsound indices the report keeps.
    crate::limits::check_memory(
        &format!("--cases {cases}"),
        cases as f64 * (64.0 + 16.0 * configs.len() as f64),
    )
    .or_bad()?;
    let cfg = rail_audit::CampaignConfig::default();
    let pb = crate::progress::Progress::new("audit", "cases", cases as u64);
    let report = audit_run::run_campaign(seed, cases, &cfg, &configs, arc.into(), Some(&pb));
    pb.finish();
    // The report first: a reader that closes stdout early must not cost the file.
    let json = serde_json::to_string_pretty(&report).expect("report serialises");
    if let Some(out) = out {
        if let Err(e) = output::write_atomic(&out, json.as_bytes()) {
            anyhow::bail!("--out {}: {e}", out.display());
        }
    }
    println!("audit: {} cases (seed {}), {} safe by the dense-time exact audit, {} colliding, {} out of limits; arc enclosure {}", report.cases, report.seed, report.audit_safe, report.audit_collisions, report.audit_limit_violations, report.arc);
    println!(
        "{:>10} {:>6} {:>10} {:>8} {:>12}",
        "partitions", "refine", "certified", "unsound", "tightness %"
    );
    for r in &report.per_partition {
        println!(
            "{:>10} {:>6} {:>10} {:>8} {:>12.1}",
            r.partitions, r.refine, r.certified, r.unsound, r.tightness_percent
        );
    }
    if report.per_partition.iter().any(|r| r.unsound > 0) {
        eprintln!("UNSOUND certificates found: see unsound_cases in the report");
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}
