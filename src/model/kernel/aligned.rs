//! Cache-line-aligned buffers for the covariance and the gain vectors ([`Aligned`]).

use std::ops::{Deref, DerefMut};

/// Bytes of the alignment [`Aligned`] gives: one cache line, one AVX-512 vector.
pub const ALIGN: usize = 64;

/// A zero-initialised buffer of `T` whose first element sits on an [`ALIGN`]-byte boundary,
/// so that the padded covariance rows and the gain vectors (whole multiples of 8 numbers)
/// start on cache lines: an unaligned 64-byte vector load touches two lines.
#[derive(Debug)]
pub struct Aligned<T> {
    buf: Vec<T>,
    off: usize,
    len: usize,
}

impl<T: Copy + num_traits::Zero> Aligned<T> {
    /// `len` zeros.
    pub fn zeroed(len: usize) -> Self {
        let size = std::mem::size_of::<T>().max(1);
        let buf = vec![T::zero(); len + ALIGN / size];
        let misalign = buf.as_ptr() as usize % ALIGN;
        let off = if misalign == 0 {
            0
        } else {
            (ALIGN - misalign) / size
        };
        Aligned { buf, off, len }
    }
}

impl<T> Deref for Aligned<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.buf[self.off..self.off + self.len]
    }
}

impl<T> DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.buf[self.off..self.off + self.len]
    }
}

impl<T: Copy + num_traits::Zero> Clone for Aligned<T> {
    fn clone(&self) -> Self {
        let mut out = Aligned::zeroed(self.len);
        out.copy_from_slice(self);
        out
    }
}
