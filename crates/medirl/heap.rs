//! The process's allocator settings. A training or inference step allocates its layer
//! outputs (up to tens of MB each) and frees them when the step ends; glibc serves
//! blocks that large with fresh `mmap`s and unmaps them on free, so every step would
//! page-fault its whole working set back in (≈ 16 % of a batch-8 ms-fcn step on the fast
//! CPU path, measured with `perf`). Keeping freed blocks in the heap lets the next step
//! reuse them. Steps repeat the same sizes, so the heap stops growing after the first.

/// Serve blocks up to glibc's largest threshold (32 MiB on 64-bit) from the heap and never
/// trim it; a no-op on other C libraries, whose allocators keep their own policies.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const MMAP_THRESHOLD: libc::c_int = 32 << 20;
        const TRIM_THRESHOLD: libc::c_int = libc::c_int::MAX;
        // SAFETY: mallopt only changes allocator parameters; it is called before any other
        // thread exists. A refused value (return 0) leaves glibc's default, which is safe.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
            libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
        }
    }
}
