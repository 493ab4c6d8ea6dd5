//! Run-time CPU feature checks shared by the vector paths (TPS evaluation, silhouettes).

use std::sync::OnceLock;

/// Whether the CPU has AVX-512F and FMA, and `SHAPEATLAS_NO_AVX512` is not set (checked once).
pub(crate) fn avx512_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("fma")
                && std::env::var_os("SHAPEATLAS_NO_AVX512").is_none()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    })
}
