//! The typed error of every fallible function in the crate.
//!
//! Messages name the argument, what was expected and what came, so that the Python
//! bindings can pass them on unchanged as `ValueError`s.

use thiserror::Error;

/// Everything that can go wrong in shapeatlas on bad input or an ill-posed problem.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum Error {
    /// An array argument has the wrong shape.
    #[error("Expected `{name}` to have shape {expected}, got {got}")]
    Shape {
        /// Name of the argument.
        name: &'static str,
        /// The expected shape, e.g. `(2000, 3)` or `(n, 3)`.
        expected: String,
        /// The shape that was given.
        got: String,
    },
    /// An array argument contains NaN or infinity.
    #[error(
        "Expected `{name}` to contain only finite values, got a non-finite value in row {row}"
    )]
    NonFinite {
        /// Name of the argument.
        name: &'static str,
        /// First row (point, shape) holding a non-finite value.
        row: usize,
    },
    /// Not enough points, shapes or centres for the problem to be determined.
    #[error("Expected `{name}` to have at least {min} {what}, got {got}")]
    TooFew {
        /// Name of the argument.
        name: &'static str,
        /// Minimum count.
        min: usize,
        /// What is counted ("points", "shapes", ...).
        what: &'static str,
        /// Count that was given.
        got: usize,
    },
    /// A scalar or option has a value outside its domain.
    #[error("Expected `{name}` to be {expected}, got {got}")]
    InvalidArgument {
        /// Name of the argument.
        name: &'static str,
        /// Description of the accepted values.
        expected: String,
        /// The value that was given.
        got: String,
    },
    /// Two rows of a point set that must be distinct are equal.
    #[error("Expected the rows of `{name}` to be distinct, got duplicates: rows {first} and {second} are equal; the system is singular (rank {rank}, expected {expected})")]
    DuplicatePoints {
        /// Name of the argument.
        name: &'static str,
        /// First row of the duplicate pair.
        first: usize,
        /// Second row of the duplicate pair.
        second: usize,
        /// Rank of the linear system (at most).
        rank: usize,
        /// Size of the linear system.
        expected: usize,
    },
    /// A linear system is singular or too ill-conditioned to solve.
    #[error("Singular system: rank {rank}, expected {expected}: {reason}")]
    SingularSystem {
        /// Numerical rank found.
        rank: usize,
        /// Rank needed for a unique solution.
        expected: usize,
        /// Why the system is singular, in words.
        reason: String,
    },
    /// A result too large to allocate (a grid, an image or a sample count far too large).
    #[error("Expected `{name}` to give a result that fits in memory, got a request for {count} values of {bytes_each} bytes")]
    TooLarge {
        /// Name of the argument that sets the size.
        name: &'static str,
        /// Number of elements requested.
        count: String,
        /// Size of one element.
        bytes_each: usize,
    },
    /// A decomposition failed to converge or produced non-finite values.
    #[error("Numerical failure in {what}: {detail}")]
    Numerical {
        /// The operation that failed.
        what: &'static str,
        /// Details.
        detail: String,
    },
}

/// Result type of the crate.
pub type Result<T> = std::result::Result<T, Error>;

/// A vector of `n` copies of `value`, or [`Error::TooLarge`] naming `name` when it cannot be
/// allocated (instead of the process aborting).
pub(crate) fn try_vec<T: Clone>(name: &'static str, n: usize, value: T) -> Result<Vec<T>> {
    // probe, then `vec!`: zero values come from `calloc` (untouched pages), which a resize of
    // a reserved vector would write byte by byte
    check_alloc(name, n, std::mem::size_of::<T>().max(1))?;
    Ok(vec![value; n])
}

/// `a · b` elements, or [`Error::TooLarge`] naming `name` when the count overflows.
pub(crate) fn checked_count(name: &'static str, a: usize, b: usize) -> Result<usize> {
    a.checked_mul(b).ok_or_else(|| Error::TooLarge {
        name,
        count: format!("{a} × {b}"),
        bytes_each: 8,
    })
}

/// Checks that `count` values of `bytes_each` bytes can be allocated, for buffers allocated
/// by other crates (faer matrices) too: no more than the machine's memory plus swap, and
/// accepted by the allocator. (An allocator that only reserves address space, as glibc with
/// overcommit or mimalloc do, accepts terabytes, and the process is killed when it writes
/// them.)
pub(crate) fn check_alloc(name: &'static str, count: usize, bytes_each: usize) -> Result<()> {
    let err = || Error::TooLarge {
        name,
        count: count.to_string(),
        bytes_each,
    };
    let bytes = count.checked_mul(bytes_each).ok_or_else(err)?;
    if bytes > isize::MAX as usize || memory_limit().is_some_and(|m| bytes > m) {
        return Err(err());
    }
    let mut probe: Vec<u8> = Vec::new();
    probe.try_reserve_exact(bytes).map_err(|_| err())?;
    Ok(())
}

/// The machine's memory plus swap in bytes (Linux: `/proc/meminfo`, read once; `None`
/// elsewhere).
fn memory_limit() -> Option<usize> {
    static LIMIT: std::sync::OnceLock<Option<usize>> = std::sync::OnceLock::new();
    *LIMIT.get_or_init(|| {
        let info = std::fs::read_to_string("/proc/meminfo").ok()?;
        let kib = |key: &str| -> Option<usize> {
            info.lines()
                .find(|l| l.starts_with(key))?
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()
        };
        let total = kib("MemTotal:")?.checked_add(kib("SwapTotal:").unwrap_or(0))?;
        total.checked_mul(1024)
    })
}

/// Checks that every value of a row-major `(rows, cols)` buffer is finite.
pub(crate) fn check_finite_rows(name: &'static str, data: &[f64], cols: usize) -> Result<()> {
    if let Some(pos) = data.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            name,
            row: pos / cols.max(1),
        });
    }
    Ok(())
}

/// Checks that every value of a matrix is finite (reporting the first bad row).
pub(crate) fn check_finite_mat(name: &'static str, m: faer::MatRef<'_, f64>) -> Result<()> {
    // traverse in memory order
    let row_major = m.col_stride().unsigned_abs() <= m.row_stride().unsigned_abs();
    let mut bad: Option<usize> = None;
    if row_major {
        for i in 0..m.nrows() {
            if !(0..m.ncols()).all(|j| m[(i, j)].is_finite()) {
                bad = Some(i);
                break;
            }
        }
    } else {
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                if !m[(i, j)].is_finite() {
                    bad = Some(bad.map_or(i, |b: usize| b.min(i)));
                }
            }
        }
    }
    match bad {
        Some(row) => Err(Error::NonFinite { name, row }),
        None => Ok(()),
    }
}

/// Formats a shape tuple like numpy does: `(3, 2)`.
pub(crate) fn shape_str(dims: &[usize]) -> String {
    match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!(
            "({})",
            dims.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

#[cfg(test)]
mod alloc_tests {
    use super::*;

    #[test]
    fn allocations_beyond_the_machine_are_refused_not_reserved() {
        // 1 PiB: address space the allocator may reserve, memory no machine here has
        let e = check_alloc("width", 1 << 47, 8).unwrap_err();
        assert!(e.to_string().contains("fits in memory"), "{e}");
        assert!(matches!(
            try_vec("width", 1 << 50, 0u8),
            Err(Error::TooLarge { name: "width", .. })
        ));
        assert!(check_alloc("width", 1 << 20, 8).is_ok());
        assert_eq!(try_vec("width", 3, 1.5f32).unwrap(), vec![1.5; 3]);
        if cfg!(target_os = "linux") {
            assert!(memory_limit().is_some_and(|m| m > 1 << 20));
        }
    }
}
