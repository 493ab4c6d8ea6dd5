//! Sparse Cholesky factorization with a reusable symbolic analysis and explicit parallelism
//! (faer's low-level API). Small supernodes gain nothing from threads: the meshes' normal
//! equations factor fastest sequentially, while the rayon pool stays free for other work.

use crate::error::{Error, Result};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// A symbolic Cholesky analysis (AMD ordering) of a lower-triangular sparsity pattern, and the
/// workspace to factor and solve with it.
pub(crate) struct SparseLlt {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    mem: MemBuffer,
    par: Par,
    factored: bool,
}

impl SparseLlt {
    /// Analyses the pattern (lower triangle, column-compressed) for `rhs_cols` right-hand sides.
    pub(crate) fn new(
        pattern: SymbolicSparseColMatRef<'_, usize>,
        rhs_cols: usize,
        par: Par,
    ) -> Result<Self> {
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Lower,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| Error::Numerical {
            what: "sparse Cholesky analysis",
            detail: format!("{e:?}"),
        })?;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(rhs_cols, par),
        ]);
        Ok(Self {
            values: vec![0.0; symbolic.len_val()],
            symbolic,
            mem: MemBuffer::new(req),
            par,
            factored: false,
        })
    }

    /// Factors `a` (lower triangle, with the analysed pattern).
    ///
    /// # Errors
    /// [`Error::Numerical`] naming `what` when `a` is not numerically positive definite.
    pub(crate) fn factor(
        &mut self,
        a: SparseColMatRef<'_, usize, f64>,
        what: &'static str,
    ) -> Result<()> {
        self.factored = false;
        let stack = MemStack::new(&mut self.mem);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.values,
                a,
                Side::Lower,
                Default::default(),
                self.par,
                stack,
                Default::default(),
            )
            .map_err(|e| Error::Numerical {
                what,
                detail: format!("the matrix is not positive definite ({e:?})"),
            })?;
        self.factored = true;
        Ok(())
    }

    /// Solves `A x = rhs` in place with the last factorization.
    pub(crate) fn solve_in_place(&mut self, rhs: MatMut<'_, f64>) {
        assert!(self.factored, "factor before solving");
        let stack = MemStack::new(&mut self.mem);
        faer::sparse::linalg::cholesky::LltRef::<'_, usize, f64>::new(&self.symbolic, &self.values)
            .solve_in_place_with_conj(Conj::No, rhs, self.par, stack);
    }
}
