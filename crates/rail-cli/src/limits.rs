//! The documented ranges of the numeric options, checked by clap before anything runs (exit
//! code 2, naming the option), and the memory a run will need, checked before it allocates.

use clap::builder::TypedValueParser;

/// A `usize` option in `lo..=hi` (clap refuses other values, naming the option and the range).
pub fn usize_in(lo: u64, hi: u64) -> impl TypedValueParser<Value = usize> {
    clap::value_parser!(u64).range(lo..=hi).map(|v| v as usize)
}

/// A finite `f64` option `>= lo` (or `> lo` when `open`) and `<= hi`.
#[derive(Clone, Copy)]
pub struct F64In {
    pub lo: f64,
    pub open: bool,
    pub hi: f64,
}

impl TypedValueParser for F64In {
    type Value = f64;
    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<f64, clap::Error> {
        let v = value.to_str().and_then(|t| t.trim().parse::<f64>().ok());
        if let Some(v) = v {
            let above = if self.open { v > self.lo } else { v >= self.lo };
            if v.is_finite() && above && v <= self.hi {
                return Ok(v);
            }
        }
        let name = arg.map_or("value".to_string(), |a| format!("--{}", a.get_long().unwrap_or("?")));
        let range = format!(
            "a finite number {} {} and <= {}",
            if self.open { ">" } else { ">=" },
            self.lo,
            self.hi
        );
        let mut err = clap::Error::raw(
            clap::error::ErrorKind::ValueValidation,
            format!(
                "invalid value '{}' for '{name}': must be {range}\n",
                value.to_string_lossy()
            ),
        );
        err = err.with_cmd(cmd);
        Err(err)
    }
}

/// `[lo, hi]`, finite.
pub fn f64_in(lo: f64, hi: f64) -> F64In {
    F64In { lo, open: false, hi }
}

/// `(lo, hi]`, finite.
pub fn f64_above(lo: f64, hi: f64) -> F64In {
    F64In { lo, open: true, hi }
}

/// Bytes of memory available to this process now (Linux `MemAvailable`); `None` where unknown.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb.saturating_mul(1024))
}

/// Refuses a run that would need more than `bytes` of memory than the machine has available
/// (`what` names the options responsible).
pub fn check_memory(what: &str, bytes: f64) -> Result<(), String> {
    const GB: f64 = 1e9;
    match available_memory() {
        Some(avail) if bytes > avail as f64 => Err(format!(
            "{what} needs about {:.1} GB of memory; this machine has {:.1} GB available",
            bytes / GB,
            avail as f64 / GB
        )),
        _ => Ok(()),
    }
}

/// Bytes free for this user on the file system holding `path` (or its nearest existing
/// ancestor); `None` where unknown.
pub fn available_disk(path: &std::path::Path) -> Option<u64> {
    let mut p = path;
    while !p.exists() {
        p = p.parent()?;
    }
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let c = std::ffi::CString::new(p.as_os_str().as_bytes()).ok()?;
        let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
        // SAFETY: a valid NUL-terminated path and a statvfs struct to fill.
        if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
            return None;
        }
        Some((st.f_bavail as u64).saturating_mul(st.f_frsize as u64))
    }
    #[cfg(not(unix))]
    {
        let _ = p;
        None
    }
}

/// Refuses a run that would write more than the disk under `path` has free.
pub fn check_disk(what: &str, path: &std::path::Path, bytes: f64) -> Result<(), String> {
    const GB: f64 = 1e9;
    match available_disk(path) {
        Some(free) if bytes > free as f64 => Err(format!(
            "{what} needs about {:.1} GB of disk at {}; {:.1} GB are free",
            bytes / GB,
            path.display(),
            free as f64 / GB
        )),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_check_refuses_the_impossible_only() {
        let here = std::env::temp_dir().join("no/such/dir");
        assert!(check_disk("--x", &here, 1.0).is_ok());
        if available_disk(&here).is_some() {
            let e = check_disk("--x 7", &here, 1e30).unwrap_err();
            assert!(e.starts_with("--x 7 needs about"), "{e}");
        }
    }

    #[test]
    fn memory_check_refuses_the_impossible_only() {
        assert!(check_memory("--x", 1.0).is_ok());
        if available_memory().is_some() {
            let e = check_memory("--x 7", 1e30).unwrap_err();
            assert!(e.starts_with("--x 7 needs about"), "{e}");
        }
    }
}
