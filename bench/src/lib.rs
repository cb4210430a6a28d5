//! mmvae-bench: the benches of every crate in one place (`bench/README.md` says what each one
//! measures and how to run it). The library holds what the benches share: [`cost`], the FLOP
//! of an inference call, and [`minor_faults`].

pub mod cost;

/// Minor page faults of this process so far (/proc/self/stat, field 10; `None` where it cannot
/// be read): a first touch of a page inside a timed call or step shows here.
pub fn minor_faults() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name, which may itself hold spaces.
    let rest = stat.rsplit_once(')')?.1;
    rest.split_whitespace().nth(7)?.parse().ok()
}
