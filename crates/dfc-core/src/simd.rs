//! The one house of the solvers' SIMD: CPU feature detection (once, cached), the dispatch every
//! vectorised kernel goes through, and the lane sums whose order every kernel reproduces.
//!
//! # Levels
//! [`level`] is detected once per process: [`Level::Avx512`] where the CPU has AVX-512F (and
//! the AVX2 set) and the environment variable `DFC_NO_AVX512` is unset, else [`Level::Avx2`] where
//! it has AVX2, FMA and POPCNT, else [`Level::Baseline`]. Each kernel takes the level it runs at (the
//! detected one, or a lower one in tests: a level above the detected one runs as the detected
//! one), so every path can be compared with every other on the same CPU.
//!
//! - Portable kernels are plain loops, `#[inline(always)]`, run through `Level::vectorised`: at
//!   [`Level::Avx2`] and above they are compiled for AVX2 (LLVM keeps 256-bit vectors even for
//!   AVX-512, so there is no AVX-512 copy of them), else for the baseline target.
//! - The explicit AVX-512 kernels (the degree kernel in `solver::compatibility`, the dot products
//!   of `solver::dfm`, the popcount of `solver::sc2`) live beside the algorithm that uses them as
//!   `#[target_feature]` functions and run where [`Level::avx512`] (or
//!   [`Level::avx512_popcount`]) says so; otherwise their portable twin runs.
//!
//! # Identical results at every level
//! Every explicit kernel performs, per output, the same IEEE operations in the same order as its
//! portable twin (lane sums included: [`sum_lanes`], [`dot_lanes`], [`dot16`]). The learning-free
//! solvers' kernels use no fused multiply-add (the compiler never contracts `a * b + c`, with or
//! without the `fma` feature). DFM's dot products do, on every path: `f32::mul_add` in the
//! portable twins, `_mm512_fmadd_ps` in the AVX-512 kernels, in the same order; a fused
//! multiply-add is correctly rounded wherever it runs (FMA instructions at [`Level::Avx2`] and
//! above, the C library's `fmaf` at [`Level::Baseline`], where DFM is therefore slow). So the
//! kernels give the same bits at every level, on every x86-64 CPU: the tests compare every kernel at every level the CPU has with the dispatched one, bit for
//! bit, and say when they cannot run AVX-512; and `DFC_NO_AVX512` changes speed only (the same
//! poses for every method, `scripts/compare_poses.py`).
//!
//! That is the promise of dfc's own code. Whole registrations also run code that picks its
//! instructions by CPU itself: faer (weighted Procrustes' SVD, the descriptor PCA of matching,
//! the eigenvector weighting; `pulp` dispatches to FMA code where the CPU has it), the system
//! `libm` (glibc selects FMA variants of `exp`, `sin`, ... by CPU) and ONNX Runtime (the
//! learned model's forward). On one CPU, results are identical run to run and whatever the
//! thread count; across CPU models, only those libraries can make them differ.

use std::sync::OnceLock;

/// The instruction sets the kernels run with, lowest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Level {
    /// The build's baseline target (x86-64: SSE2), or any non-x86-64 CPU.
    Baseline,
    /// AVX2, FMA and POPCNT: the portable kernels compiled for them.
    Avx2,
    /// AVX-512F as well: the explicit AVX-512 kernels (unless `DFC_NO_AVX512` is set).
    Avx512,
}

/// What the CPU has, detected once.
#[derive(Debug, Clone, Copy)]
struct Detected {
    level: Level,
    /// AVX-512 VPOPCNTDQ, where `level` is [`Level::Avx512`].
    vpopcntdq: bool,
}

fn detected() -> Detected {
    static DETECTED: OnceLock<Detected> = OnceLock::new();
    *DETECTED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            let avx2 = has!("avx2") && has!("fma") && has!("popcnt");
            let avx512 = avx2 && has!("avx512f") && std::env::var_os("DFC_NO_AVX512").is_none();
            let level = if avx512 {
                Level::Avx512
            } else if avx2 {
                Level::Avx2
            } else {
                Level::Baseline
            };
            Detected { level, vpopcntdq: avx512 && has!("avx512vpopcntdq") }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Detected { level: Level::Baseline, vpopcntdq: false }
    })
}

/// The level the kernels run at in this process: detected once, `DFC_NO_AVX512` honoured.
#[must_use]
pub fn level() -> Level {
    detected().level
}

impl Level {
    /// Every level the CPU runs, lowest first (for tests comparing the paths).
    #[must_use]
    pub fn available() -> Vec<Level> {
        [Level::Baseline, Level::Avx2, Level::Avx512].into_iter().filter(|&l| l <= level()).collect()
    }

    /// Whether the AVX2 kernels run at this level: it asks for at least AVX2 and the CPU has
    /// AVX2, FMA and POPCNT (so a `true` is the safety condition of calling a function compiled
    /// with `avx2`, `fma` or `popcnt` enabled).
    #[must_use]
    pub fn avx2(self) -> bool {
        self >= Level::Avx2 && level() >= Level::Avx2
    }

    /// Whether the explicit AVX-512F kernels run at this level: it asks for them and the CPU has
    /// them (so a `true` is the safety condition of calling an `avx512f` function).
    #[must_use]
    pub fn avx512(self) -> bool {
        self == Level::Avx512 && level() == Level::Avx512
    }

    /// Whether the AVX-512 popcount kernel runs at this level: [`Self::avx512`], and the CPU has
    /// AVX-512 VPOPCNTDQ.
    #[must_use]
    pub fn avx512_popcount(self) -> bool {
        self.avx512() && detected().vpopcntdq
    }

    /// Runs `f` compiled for AVX2, FMA and POPCNT at [`Level::Avx2`] and above, where the CPU has
    /// them, else for the baseline: the one dispatch of the portable kernels, which are
    /// `#[inline(always)]` so that each copy is vectorised for its instruction set. Both copies
    /// perform the same IEEE operations in the same order (`fma` only lets `f32::mul_add` be one
    /// instruction instead of a call).
    #[inline(always)]
    pub(crate) fn vectorised<T>(self, f: impl FnOnce() -> T) -> T {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2,fma,popcnt")]
            fn avx2<T>(f: impl FnOnce() -> T) -> T {
                f()
            }
            if self.avx2() {
                // SAFETY: the CPU supports AVX2, FMA and POPCNT (`Level::avx2`).
                #[allow(unsafe_code)]
                return unsafe { avx2(f) };
            }
        }
        f()
    }
}

/// Runs `f` through [`Level::vectorised`] at the detected [`level`].
#[inline(always)]
pub(crate) fn vectorised<T>(f: impl FnOnce() -> T) -> T {
    level().vectorised(f)
}

/// Adds eight lanes in the fixed order of every lane sum: `((0 + 4) + (1 + 5)) + ((2 + 6) + (3 + 7))`.
#[inline(always)]
#[must_use]
pub fn combine8(l: &[f32; 8]) -> f32 {
    ((l[0] + l[4]) + (l[1] + l[5])) + ((l[2] + l[6]) + (l[3] + l[7]))
}

/// Sum of `v` over eight interleaved lanes (vectorisable, and always in the same order): lane `k`
/// adds `v[8 c + k]` for `c` ascending, the lanes are combined by [`combine8`], then the
/// `len % 8` last values are added in order.
#[inline(always)]
#[must_use]
pub fn sum_lanes(v: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let chunks = v.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for k in 0..8 {
            lanes[k] += c[k];
        }
    }
    let mut s = combine8(&lanes);
    for x in rest {
        s += x;
    }
    s
}

/// Dot product over eight interleaved lanes, in the order of [`sum_lanes`] (a multiply, then an
/// add: no FMA).
#[inline(always)]
#[must_use]
pub fn dot_lanes(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            lanes[k] += x[k] * y[k];
        }
    }
    let mut s = combine8(&lanes);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Runs `check` at every level the CPU has, lowest first, for tests that compare each path with
/// the dispatched one ([`level`]); says on stderr when AVX-512 cannot be compared here.
/// Dot product over sixteen interleaved lanes (one AVX-512 vector): lane `k` is
/// `fma(a[16 c + k], b[16 c + k], lane)` for `c` ascending, lanes `k` and `k + 8` are added, those
/// eight `s` are added as `((s0 + s4) + (s2 + s6)) + ((s1 + s5) + (s3 + s7))`, then the
/// `len % 16` last products are added in order (a multiply, then an add). The portable twin of
/// DFM's AVX-512 dot products (`solver::dfm`), bit for bit.
#[inline(always)]
#[must_use]
pub fn dot16(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 16];
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let ca = a.chunks_exact(16);
    let cb = b.chunks_exact(16);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..16 {
            lanes[k] = x[k].mul_add(y[k], lanes[k]);
        }
    }
    let mut s = combine16(&lanes);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// The sixteen lanes of [`dot16`] added in its order.
#[inline(always)]
#[must_use]
pub fn combine16(l: &[f32; 16]) -> f32 {
    let s: [f32; 8] = std::array::from_fn(|k| l[k] + l[k + 8]);
    ((s[0] + s[4]) + (s[2] + s[6])) + ((s[1] + s[5]) + (s[3] + s[7]))
}

#[cfg(test)]
pub(crate) fn for_each_level(what: &str, mut check: impl FnMut(Level)) {
    if level() < Level::Avx512 {
        eprintln!(
            "skipped: no AVX-512 on this CPU (or DFC_NO_AVX512 is set): {what} compared at {:?} only",
            Level::available()
        );
    }
    for l in Level::available() {
        check(l);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_sums() {
        let v: Vec<f32> = (0..37).map(|i| i as f32).collect();
        assert_eq!(sum_lanes(&v), 666.0);
        let squares = (0..37).map(|i| (i * i) as f32).sum::<f32>();
        assert_eq!(dot_lanes(&v, &v), squares);
        assert_eq!(dot16(&v, &v), squares);
    }

    #[test]
    fn levels_are_ordered_and_capped_by_the_cpu() {
        let all = Level::available();
        assert_eq!(all.first(), Some(&Level::Baseline));
        assert_eq!(all.last(), Some(&level()));
        assert!(!Level::Avx2.avx512() && !Level::Baseline.avx512_popcount());
        assert_eq!(Level::Avx512.avx512(), level() == Level::Avx512);
        if level() < Level::Avx512 {
            eprintln!("skipped: no AVX-512 on this CPU (or DFC_NO_AVX512 is set); level {:?}", level());
        }
    }
}
