//! Element-wise loops at the widest vector width the CPU has (AVX-512, else AVX2).

/// Defines `[vis] fn name(args) body` that runs `body` compiled for AVX-512 when the CPU has
/// it, else for AVX2 when it has that (both detected at run time), else for the build's
/// baseline. Meant for element-wise loops: each element's arithmetic is the same at any
/// width (no sum is reordered, and no multiply and add are fused, since Rust never
/// contracts them on its own), so every tier gives the same bits.
macro_rules! elementwise_simd {
    ($vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $vis fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn plain($($arg: $ty),*) $body
            /// # Safety
            /// The CPU must support AVX-512F.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            unsafe fn avx512($($arg: $ty),*) {
                plain($($arg),*)
            }
            /// # Safety
            /// The CPU must support AVX2.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            unsafe fn avx2($($arg: $ty),*) {
                plain($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F, checked just above.
                    unsafe { avx512($($arg),*) };
                    return;
                }
                if std::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2, checked just above.
                    unsafe { avx2($($arg),*) };
                    return;
                }
            }
            plain($($arg),*)
        }
    };
}

pub(crate) use elementwise_simd;
