//! The two-step (Richtmyer) Lax–Wendroff update of a vessel's interior nodes: fluxes and
//! sources at the nodes ([`Vessel::prepare`], with the CFL and sanity probes), then the
//! half nodes at t + dt/2 and the interior at t + dt ([`Vessel::advance_interior`]).
//! One generic kernel per tube law and taper, compiled once more for AVX2 and picked at
//! run time; both builds give the same bits.

use super::Vessel;
use super::tube_law::{BenchmarkKernel, LawKernel, LawKind, OlufsenKernel};

/// Speeds and sanity probes of one vessel's state, from [`Vessel::prepare`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct Probe {
    /// max |u|, cm/s.
    pub umax: f64,
    /// max c², cm²/s².
    pub c2max: f64,
    /// Sum of fluxes and sources: non-finite iff something in the state is.
    pub finite_probe: f64,
}

/// Whether the 4-wide (AVX2) build of the kernels can run here (detected once, cached).
#[cfg(target_arch = "x86_64")]
#[inline]
fn wide_simd() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

impl Vessel {
    /// Step 0: fluxes and sources at the nodes for the current state, and the probes
    /// used for the CFL time step and the state check.
    pub(crate) fn prepare(&mut self) -> Probe {
        #[cfg(target_arch = "x86_64")]
        if wide_simd() {
            // SAFETY: `wide_simd` checked at run time that this CPU has AVX2.
            return unsafe { self.prepare_avx2() };
        }
        self.prepare_any()
    }

    /// Steps 1 and 2: the Lax–Wendroff update of the interior nodes 1..n−1 over `dt`,
    /// using the fluxes from [`Self::prepare`]; then the end nodes take the values the
    /// boundaries/junctions computed.
    pub(crate) fn advance_interior(&mut self, dt: f64) {
        #[cfg(target_arch = "x86_64")]
        if wide_simd() {
            // SAFETY: `wide_simd` checked at run time that this CPU has AVX2.
            unsafe { self.advance_avx2(dt) };
        } else {
            self.advance_any(dt);
        }
        #[cfg(not(target_arch = "x86_64"))]
        self.advance_any(dt);
        let n = self.nodes();
        (self.a[0], self.q[0]) = self.new_left;
        (self.a[n - 1], self.q[n - 1]) = self.new_right;
    }

    // The same kernels compiled for 4-wide f64 vectors. Only element-wise IEEE
    // operations (no FMA contraction) and fixed 4-lane reductions, so both builds give
    // bit-identical results; the wide one is ~1.3× faster on the sqrt/div-bound loops.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn prepare_avx2(&mut self) -> Probe {
        self.prepare_any()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn advance_avx2(&mut self, dt: f64) {
        self.advance_any(dt)
    }

    #[inline(always)]
    fn prepare_any(&mut self) -> Probe {
        match (self.law, self.tapered) {
            (LawKind::Benchmark, false) => self.prepare_k::<BenchmarkKernel, false>(),
            (LawKind::Benchmark, true) => self.prepare_k::<BenchmarkKernel, true>(),
            (LawKind::Olufsen, false) => self.prepare_k::<OlufsenKernel, false>(),
            (LawKind::Olufsen, true) => self.prepare_k::<OlufsenKernel, true>(),
        }
    }

    #[inline(always)]
    fn advance_any(&mut self, dt: f64) {
        match (self.law, self.tapered) {
            (LawKind::Benchmark, false) => self.advance_k::<BenchmarkKernel, false>(dt),
            (LawKind::Benchmark, true) => self.advance_k::<BenchmarkKernel, true>(dt),
            (LawKind::Olufsen, false) => self.advance_k::<OlufsenKernel, false>(dt),
            (LawKind::Olufsen, true) => self.advance_k::<OlufsenKernel, true>(dt),
        }
    }

    #[inline(always)]
    fn prepare_k<K: LawKernel, const TAPER: bool>(&mut self) -> Probe {
        // Independent lanes so the max/sum reductions vectorise without reassociation.
        const L: usize = 4;
        let n = self.nodes();
        let (a, q) = (&self.a[..n], &self.q[..n]);
        let (fk, cw) = (&self.flux_k[..n], &self.cw[..n]);
        let (ca, cx) = if TAPER {
            (&self.src_a[..n], &self.src_x[..n])
        } else {
            (&a[..0], &a[..0])
        };
        let (fq, sq) = (&mut self.fq[..n], &mut self.sq[..n]);
        let (k0, k1) = (self.kappa0, self.kappa1);
        // Pass 1 (vectorises): fluxes, sources, |u| and c² per node; the latter two go
        // to the half-node scratch arrays, free until `advance_interior`.
        let (uabs, c2) = (&mut self.qh[..], &mut self.fqh[..]);
        let m = n - 1;
        for i in 0..m {
            let (ai, qi) = (a[i], q[i]);
            let s = ai.sqrt();
            let u = qi / ai;
            fq[i] = qi * u + K::flux(ai, s, fk[i]);
            let mut src = -(k0 + k1 * s) * u;
            if TAPER {
                src += K::geom(ai, s, ca[i], cx[i]);
            }
            sq[i] = src;
            uabs[i] = u.abs();
            c2[i] = K::c2(s, cw[i]);
        }
        // The last node separately (the scratch arrays have n − 1 entries).
        let (ai, qi) = (a[m], q[m]);
        let s = ai.sqrt();
        let u = qi / ai;
        fq[m] = qi * u + K::flux(ai, s, fk[m]);
        sq[m] = -(k0 + k1 * s) * u
            + if TAPER {
                K::geom(ai, s, ca[m], cx[m])
            } else {
                0.0
            };
        let mut umax = [u.abs(); L];
        let mut c2max = [K::c2(s, cw[m]); L];
        let mut probe = [0.0f64; L];
        // Pass 2: reductions in independent lanes.
        let (uc, cc) = (uabs[..m].chunks_exact(L), c2[..m].chunks_exact(L));
        let (ur, cr) = (uc.remainder(), cc.remainder());
        for (uu, c2c) in uc.zip(cc) {
            for l in 0..L {
                umax[l] = umax[l].max(uu[l]);
                c2max[l] = c2max[l].max(c2c[l]);
            }
        }
        for (x, y) in ur.iter().zip(cr) {
            umax[0] = umax[0].max(*x);
            c2max[0] = c2max[0].max(*y);
        }
        let (fc, sc) = (fq.chunks_exact(L), sq.chunks_exact(L));
        let (frm, srm) = (fc.remainder(), sc.remainder());
        for (f, sr) in fc.zip(sc) {
            for l in 0..L {
                probe[l] += f[l] + sr[l];
            }
        }
        for (f, sr) in frm.iter().zip(srm) {
            probe[0] += f + sr;
        }
        // A NaN anywhere makes `probe` NaN (A < 0 gives a NaN square root, A = 0 an infinity).
        Probe {
            umax: umax.into_iter().fold(0.0, f64::max),
            c2max: c2max.into_iter().fold(0.0, f64::max),
            finite_probe: probe.iter().sum(),
        }
    }

    #[inline(always)]
    fn advance_k<K: LawKernel, const TAPER: bool>(&mut self, dt: f64) {
        let n = self.nodes();
        let m = n - 1;
        let lam = dt / self.dx;
        let hl = 0.5 * lam;
        let qdt = 0.25 * dt;
        let hdt = 0.5 * dt;
        let (k0, k1) = (self.kappa0, self.kappa1);
        {
            // Step 1: half nodes i+1/2 at t + dt/2. Left/right neighbours as equal-length
            // slices so the loop has no bounds checks and vectorises.
            let (al, ar) = (&self.a[..m], &self.a[1..n]);
            let (ql, qr) = (&self.q[..m], &self.q[1..n]);
            let (fl, fr) = (&self.fq[..m], &self.fq[1..n]);
            let (sl, sr) = (&self.sq[..m], &self.sq[1..n]);
            let fk = &self.flux_k_h[..m];
            let (ca, cx) = if TAPER {
                (&self.src_a_h[..m], &self.src_x_h[..m])
            } else {
                (&al[..0], &al[..0])
            };
            let (qh, fqh, sqh) = (&mut self.qh[..m], &mut self.fqh[..m], &mut self.sqh[..m]);
            for i in 0..m {
                let ah = 0.5 * (al[i] + ar[i]) - hl * (qr[i] - ql[i]);
                let qhi = 0.5 * (ql[i] + qr[i]) - hl * (fr[i] - fl[i]) + qdt * (sl[i] + sr[i]);
                let s = ah.sqrt();
                let u = qhi / ah;
                qh[i] = qhi;
                fqh[i] = qhi * u + K::flux(ah, s, fk[i]);
                let mut src = -(k0 + k1 * s) * u;
                if TAPER {
                    src += K::geom(ah, s, ca[i], cx[i]);
                }
                sqh[i] = src;
            }
        }
        // Step 2: interior nodes 1..n−1 at t + dt.
        let k = m - 1;
        let (qa, qb) = (&self.qh[..k], &self.qh[1..m]);
        let (fa, fb) = (&self.fqh[..k], &self.fqh[1..m]);
        let (sa, sb) = (&self.sqh[..k], &self.sqh[1..m]);
        let (a, q) = (&mut self.a[1..m], &mut self.q[1..m]);
        for i in 0..k {
            a[i] -= lam * (qb[i] - qa[i]);
            q[i] += hdt * (sb[i] + sa[i]) - lam * (fb[i] - fa[i]);
        }
    }
}
