//! Allocator tuning shared by the binary and the benchmarks (so both measure the same).

/// Keeps large tensors on glibc's heap instead of one `mmap` / `munmap` each: every
/// `munmap` of a freed tensor shoots down the TLB of all cores and the next allocation
/// faults in freshly zeroed pages, which cost about a fifth of a learned registration's
/// CPU time (perf). Memory is still returned to the system above the trim threshold
/// (1 GiB). Call it first thing in `main`, before any thread starts; a no-op off glibc.
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; called before any thread starts.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 512 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}
