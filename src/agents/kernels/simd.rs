//! Element-wise loops at AVX-512's width where the CPU has it.

/// Defines `fn name(args) body` that runs `body` compiled for AVX-512 when the CPU has
/// it (detected at run time) and for the build's baseline otherwise. Meant for
/// element-wise loops: each element's arithmetic is the same at either width (no sum is
/// reordered), so both give the same bits.
macro_rules! elementwise_avx512 {
    (fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn plain($($arg: $ty),*) $body
            /// # Safety
            /// The CPU must support AVX-512F.
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            unsafe fn avx512($($arg: $ty),*) {
                plain($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F, checked just above.
                unsafe { avx512($($arg),*) };
                return;
            }
            plain($($arg),*)
        }
    };
}

pub(crate) use elementwise_avx512;
