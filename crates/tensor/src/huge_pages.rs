//! Large read-mostly buffers on transparent huge pages.
//!
//! A batch-1 U-Net step streams every weight once from memory; with 4 KiB pages each weight
//! stream crosses a page (and a TLB entry) every 4 KiB. On Linux with transparent huge pages
//! in `madvise` mode (the common default), [`on_huge_pages`] asks for 2 MiB pages on the
//! copy's memory before it is first written. Elsewhere, or when the kernel declines, it is a
//! plain copy: the contents are the same either way.

/// Bytes from which a copy asks for huge pages (a smaller buffer spans at most one huge page).
pub const MIN_BYTES: usize = 4 << 20;

/// `v` on huge pages: at or above [`MIN_BYTES`] on Linux, its values copied into a fresh
/// vector whose 2 MiB-aligned interior was advised as huge pages (`madvise(MADV_HUGEPAGE)`)
/// before any of it was touched; otherwise `v` itself, uncopied.
pub fn on_huge_pages<T: Copy>(v: Vec<T>) -> Vec<T> {
    let bytes = std::mem::size_of_val(&v[..]);
    if !cfg!(target_os = "linux") || bytes < MIN_BYTES {
        return v;
    }
    let mut out: Vec<T> = Vec::with_capacity(v.len());
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let start = out.as_ptr() as usize;
        let (lo, hi) = (start.next_multiple_of(HUGE), (start + bytes) / HUGE * HUGE);
        if hi > lo {
            // SAFETY: [lo, hi) lies inside the vector's own allocation (its capacity covers
            // `bytes` from `start`); MADV_HUGEPAGE changes only how the kernel backs those
            // pages, never their contents, and its failure is harmless (ignored).
            unsafe {
                libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
            }
        }
    }
    out.extend_from_slice(&v);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copies_are_equal_small_and_large() {
        let small: Vec<f32> = (0..100).map(|i| i as f32).collect();
        assert_eq!(on_huge_pages(small.clone()), small);
        let large: Vec<u16> = (0..(MIN_BYTES / 2 + 12345)).map(|i| i as u16).collect();
        assert_eq!(on_huge_pages(large.clone()), large);
        assert!(on_huge_pages::<f32>(Vec::new()).is_empty());
    }
}
