//! Allocator settings of the service. A monitoring observation allocates ~50 MB of short-lived
//! buffers (3 × 300k-point clouds and their voxel records); glibc's defaults hand such blocks
//! back to the kernel on free and fault them in again, page by page, on the next observation,
//! which on a VM shows up as latency spikes. Keeping freed memory in the process (it is reused
//! by the next observation; the resident size stays at its peak) removes them.

/// Makes glibc keep freed memory for reuse: large blocks from the heap instead of fresh
/// mappings (up to glibc's 32 MiB ceiling), and no trimming of the heap top. Linux/glibc only;
/// a no-op elsewhere.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; it is called before the heavy work.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 64 << 20);
    }
}
