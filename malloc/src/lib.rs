//! Keeps a worker's resident memory close to what it holds.
//!
//! A worker allocates and frees wind records of tens of megabytes. glibc's allocator serves a block
//! above its mmap threshold (128 KiB at start) with its own mapping and unmaps it when freed, but it also
//! raises the threshold to the size of every mapped block that is freed (up to 32 MiB) and the heap's
//! trim threshold to twice that. After the first record is evicted, every block below ~27 MiB (deck
//! loads, FFT buffers, road profiles, gRPC buffers) then comes from the per-thread heaps, which are
//! trimmed only at their top: on the quick campaign with `--cache-mb 512` the worker's peak resident
//! set was about 180 MB above its live data (measured in `docs/farm.md`, "Memory").
//!
//! [`keep_large_blocks_mapped`] fixes the threshold at 4 MiB (which also switches off the dynamic
//! adjustment), so records and their synthesis buffers are always returned to the OS when freed while
//! a job's own buffers (a few hundred KiB) stay on the heaps: at glibc's initial 128 KiB every job
//! mapped and faulted in fresh pages, which cost about 15 % of the paper campaign's throughput. It
//! changes where memory comes from, never a value, so results are unaffected. On other platforms it
//! does nothing.

/// The fixed mmap threshold, bytes.
pub const MMAP_THRESHOLD: usize = 4 << 20;

/// Sets glibc's mmap threshold to [`MMAP_THRESHOLD`] for this process; returns whether the
/// allocator accepted it (always `false` where there is nothing to set).
pub fn keep_large_blocks_mapped() -> bool {
    imp::set()
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
mod imp {
    pub fn set() -> bool {
        // SAFETY: mallopt only changes an allocator parameter; it takes two integers, touches no
        // memory of ours and is thread-safe in glibc (it takes the arena locks).
        #[allow(unsafe_code)]
        let r =
            unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, super::MMAP_THRESHOLD as libc::c_int) };
        r == 1
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
mod imp {
    pub fn set() -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_allocator_takes_the_setting_on_linux_gnu() {
        let expected = cfg!(all(target_os = "linux", target_env = "gnu"));
        assert_eq!(super::keep_large_blocks_mapped(), expected);
        // Large blocks still work after it.
        let v = vec![1u8; 64 << 20];
        assert_eq!(v.iter().map(|&b| b as usize).sum::<usize>(), 64 << 20);
    }
}
