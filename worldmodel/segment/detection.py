"""Primitive detection inside one smooth region: Efficient RANSAC (Schnabel, Wahl & Klein
2007) with localized sampling, scores on a random subset, exact evaluation of the best
candidates (largest connected component of inliers, refitted while it grows), the
paper's stopping rule, parsimony (a simpler shape about as good wins) and thin pipes.
"""

from __future__ import annotations

import math

import numpy as np

from ..fit.geometric import circle_kasa, refit_shape, signed_residual
from .candidates import (
    NPARAMS,
    SAMPLE_SIZE,
    SIMPLER,
    Context,
    Found,
    cylinder_from_normals,
    dist_normal,
    is_thin,
    plausible,
    root_mean_square,
    shift_params,
    simple_init,
    solve_minimal,
)

__all__ = ["RegionDetector"]


def _draws_needed(size: float, alive: int, k: int, p_miss: float) -> int:
    """Candidates of a kind with k-point samples needed so that a shape of ``size`` points
    among ``alive`` would have been sampled with probability 1 - p_miss.

    A sample hits the shape when its first point does (size / alive) and each further,
    locally drawn point stays on it (taken as 1/2, and 1/2 for the level of locality),
    Schnabel et al.'s conservative estimate."""
    p = min(1.0, size / max(alive, 1)) * 0.5 ** k
    if p >= 1.0:
        return 1
    return math.ceil(math.log(p_miss) / math.log1p(-p))


def _bounds(hits: np.ndarray, n_alive: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Two-sigma bounds of a shape's size from its hits on a random subset of m points."""
    spread = 2 * np.sqrt(hits) + 1
    return (hits - spread) * n_alive / m, (hits + spread) * n_alive / m


class RegionDetector:
    """Efficient RANSAC inside one smooth region (local indices 0..n-1)."""

    def __init__(self, ctx: Context, ridx: np.ndarray, ei: np.ndarray, ej: np.ndarray,
                 rng: np.random.Generator) -> None:
        self.ctx = ctx
        self.ridx = ridx
        self.p = ctx.points[ridx]
        self.n = ctx.normals[ridx]
        self.ei, self.ej = ei, ej
        self.rng = rng
        self.alive = np.ones(len(ridx), bool)
        self.sampler = ctx.topo.sampler(ridx, ctx.extent, ctx.spacing)
        self.eps = ctx.eps[ridx]
        self.origin = self.p.mean(axis=0)
        self.p32 = (self.p - self.origin).astype(np.float32)
        self.n32 = self.n.astype(np.float32)
        self.rough: list[np.ndarray] = []
        self.taken = np.zeros(len(ridx), bool)
        self.calibrated = False

    # -- candidates --
    def _generate(self, kind: str, count: int, alive_idx: np.ndarray) -> np.ndarray:
        k = SAMPLE_SIZE[kind]
        rng = self.rng
        seeds = alive_idx[rng.integers(len(alive_idx), size=count)]
        level = rng.integers(self.sampler.levels, size=count)
        idx = [seeds]
        ok = np.ones(count, bool)
        for _ in range(k - 1):
            o = self.sampler.draw(seeds, level, rng)
            ok &= o >= 0
            o = np.where(ok, o, 0)
            ok &= self.alive[o]
            for prev in idx:
                ok &= o != prev
            idx.append(o)
        if not np.any(ok):
            return np.zeros((0, NPARAMS[kind]))
        sel = np.stack(idx, axis=1)[ok]
        c = self.ctx
        eps = float(np.median(self.eps[sel[:, 0]]))
        params, valid = solve_minimal(kind, self.p[sel], self.n[sel], eps, c.cos_a, c.r_min, c.r_max)
        return params[valid]

    def _score(self, kind: str, params: np.ndarray, sub: np.ndarray) -> np.ndarray:
        """Inliers of each candidate among the points ``sub``. Single precision is plenty
        for a score (centred coordinates, micrometre rounding) and twice as fast."""
        hits = np.zeros(len(params))
        step = max(1, 1_000_000 // max(len(sub), 1))
        ps, ns = self.p32[sub], self.n32[sub]
        es = self.eps[sub].astype(np.float32)
        shifted = shift_params(kind, params, self.origin).astype(np.float32)
        for s in range(0, len(params), step):
            d, c = dist_normal(kind, shifted[s:s + step], ps, ns, centre=False)
            hits[s:s + step] = np.count_nonzero((d < es) & (c > self.ctx.cos_a), axis=1)
        return hits

    # -- exact evaluation: largest connected component of the inliers, refitted --
    def _inliers(self, kind: str, params: np.ndarray, alive_idx: np.ndarray) -> np.ndarray:
        # single precision on centred coordinates, as for scores
        d, c = dist_normal(kind, shift_params(kind, params[None], self.origin).astype(np.float32),
                            self.p32[alive_idx], self.n32[alive_idx], centre=False)
        return alive_idx[(d[0] < self.eps[alive_idx]) & (c[0] > self.ctx.cos_a)]

    def _component(self, inl: np.ndarray) -> np.ndarray:
        if len(inl) < self.ctx.tau:
            return inl[:0]
        comp = self.ctx.topo.components(self.ridx[inl])
        counts = np.bincount(comp)
        return inl[comp == np.argmax(counts)]

    def exact(self, kind: str, params: np.ndarray, alive_idx: np.ndarray
              ) -> tuple[int, np.ndarray, np.ndarray]:
        """Size, members (local) and refitted parameters of a candidate; size 0 when its
        largest component is below the minimum support or does not cover its footprint
        (a band where a rough surface crosses the shape)."""
        members = self._component(self._inliers(kind, params, alive_idx))
        # refit and re-collect while the support still grows (a rough minimal-sample
        # candidate converges onto its surface in a few rounds)
        for _ in range(4):
            if len(members) < self.ctx.tau:
                break
            fit_idx = members if len(members) <= 1000 else self.rng.choice(members, 1000, replace=False)
            new = refit_shape(kind, params, self.p[fit_idx])
            if not plausible(kind, new, self.ctx):
                break
            inl = self._inliers(kind, new, alive_idx)
            if len(inl) < len(members):
                break  # its largest component cannot have grown: no components needed
            grown = self._component(inl)
            if len(grown) < len(members):
                break
            params, previous, members = new, len(members), grown
            if len(members) < 1.05 * previous:
                break
        if len(members) < self.ctx.tau:
            return 0, members, params
        if self._coverage(members) < self.ctx.min_coverage:
            # a band where a rough surface crosses the shape: those points hold no
            # primitive of this kind worth sampling again (assignment may still claim them)
            self.rough.append(members)
            return 0, members, params
        return len(members), members, params

    def noise_ratio(self, kind: str, params: np.ndarray) -> float:
        """Robust spread of the residuals of this region's points near a shape, in units of
        the preprocessing noise estimate: about 1 for white sensor noise, more where the
        noise is correlated (stereo), which a normal's small window does not see."""
        d, c = dist_normal(kind, params[None], self.p, self.n)
        e = self.eps
        near = (d[0] < 4 * e) & (c[0] > self.ctx.cos_a)
        if np.count_nonzero(near) < 20:
            return 1.0
        r = signed_residual(kind, params, self.p[near]) / (e[near] / 3.0)
        return 1.4826 * float(np.median(np.abs(r - np.median(r))))

    def _coverage(self, members: np.ndarray) -> float:
        """Share of the region's points near the members (two grid cells or one cluster
        voxel), other than those of shapes already extracted, that are members: ~1 on a
        real surface, low on a band where a rough surface crosses a shape."""
        near = self.ctx.topo.near(self.ridx[members], self.ridx[~self.taken])
        return len(members) / max(near, len(members))

    def _simpler(self, kind: str, params: np.ndarray, members: np.ndarray, alive_idx: np.ndarray
                 ) -> tuple[str, np.ndarray, np.ndarray]:
        """Parsimony: a plane (or a cylinder for a cone) that explains about as many points
        about as closely wins."""
        rms = root_mean_square(signed_residual(kind, params, self.p[members]))
        if kind == "sphere":
            # a band of a large cylinder also looks like a sphere locally: the cylinder
            # whose axis the members' normals are perpendicular to may explain more
            init = cylinder_from_normals(self.p[members], self.n[members])
            if init is not None and plausible("cylinder", init, self.ctx):
                size, mem, par = self.exact("cylinder", init, alive_idx)
                if size > 1.02 * len(members):
                    kind, params, members = "cylinder", par, mem
                    rms = root_mean_square(signed_residual(kind, params, self.p[members]))
        for simple in SIMPLER.get(kind, ()):
            init = simple_init(simple, kind, params, self.p[members])
            if init is None:
                continue
            size, mem, par = self.exact(simple, init, alive_idx)
            if size == 0 or root_mean_square(signed_residual(simple, par, self.p[mem])) > 1.25 * rms:
                continue
            if size >= 0.9 * len(members):
                return simple, par, mem
            # what the curved shape gains over the simpler one is a band of a rough
            # surface beside it (a plate's edge on vermiculite), not more of a surface
            gain = np.setdiff1d(members, mem, assume_unique=True)  # local indices, each once
            if size >= 0.5 * len(members) and self._coverage(gain) < self.ctx.min_coverage:
                return simple, par, mem
        return kind, params, members

    def run(self, calibrate: bool = False) -> list[Found]:
        """Detect shapes. With ``calibrate``, the first plane found (planes fit exactly, so
        their residuals are noise) rescales every point's epsilon by its
        :meth:`noise_ratio` (clamped to [1, 3]) before it is extracted; ``calibrated``
        tells whether that happened."""
        ctx = self.ctx
        found: list[Found] = []
        kinds = ctx.kinds
        draws = dict.fromkeys(kinds, 0)
        # pool entries: kind, params, score (lower bound, or exact size), exact?, members
        pool: list[tuple[str, np.ndarray, float, bool, np.ndarray | None]] = []
        if "cylinder" in kinds:
            thin = self._thin_cylinder()
            if thin is not None:
                found.append(thin)
                self._prune()
        alive_idx = np.nonzero(self.alive)[0]
        sub = self._subset(alive_idx)
        best_exact = 0
        for _ in range(1000):
            n_alive = len(alive_idx)
            if n_alive < ctx.tau:
                break
            # evaluate exactly, best first, the candidates that may beat the best exact one
            for _ in range(ctx.exact_per_round):
                cand = [(e, i) for i, (_, _, e, ex, _) in enumerate(pool) if not ex and e > best_exact]
                if not cand:
                    break
                _, i = max(cand)
                kind, params, _, _, _ = pool[i]
                size, members, params = self.exact(kind, params, alive_idx)
                pool[i] = (kind, params, float(size), True, members)
                best_exact = max(best_exact, size)
            pool = [t for t in pool if not (t[3] and t[2] < ctx.tau)]
            if self.rough:
                for band in self.rough:
                    self.alive[band] = False
                self.rough = []
                n_before = n_alive
                self._prune()
                alive_idx = np.nonzero(self.alive)[0]
                n_alive = len(alive_idx)
                keep = n_alive / max(n_before, 1)
                draws = {k: int(v * keep) for k, v in draws.items()}
                sub = self._subset(alive_idx)
                pool = self._rescore(pool, sub, n_alive) if n_alive else []
                best_exact = max([e for (_, _, e, ex, _) in pool if ex], default=0)
                if n_alive < ctx.tau:
                    break
            target = max(best_exact, ctx.tau)
            need = {k: _draws_needed(target, n_alive, SAMPLE_SIZE[k], ctx.p_miss) - draws[k] for k in kinds}
            pending = any(not ex and e > best_exact for (_, _, e, ex, _) in pool)
            if all(v <= 0 for v in need.values()) and not pending:
                if best_exact < ctx.tau:
                    break
                # a larger shape would have been found by now: extract the best one
                i = int(np.argmax([e if ex else -1.0 for (_, _, e, ex, _) in pool]))
                kind, params, _, _, members = pool.pop(i)
                kind, params, members = self._simpler(kind, params, members, alive_idx)
                if calibrate and kind == "plane":
                    calibrate = False
                    self.calibrated = True
                    ratio = min(max(self.noise_ratio(kind, params), 1.0), 3.0)
                    if ratio > 1.05:
                        ctx.eps *= ratio
                        self.eps = ctx.eps[self.ridx]
                        size, mem, par = self.exact(kind, params, alive_idx)
                        if size >= len(members):
                            members, params = mem, par
                found.append(Found(kind, params, self.ridx[members]))
                self.alive[members] = False
                self.taken[members] = True
                self._prune()
                # Earlier samples count for the points still alive only in proportion:
                # their first points were drawn from the old alive set.
                keep = np.count_nonzero(self.alive) / max(n_alive, 1)
                draws = {k: int(v * keep) for k, v in draws.items()}
                alive_idx = np.nonzero(self.alive)[0]
                sub = self._subset(alive_idx)
                pool = self._rescore(pool, sub, len(alive_idx))
                best_exact = 0
                continue
            for kind in kinds:
                if need[kind] <= 0:
                    continue
                b = int(min(max(need[kind], 32), ctx.batch))
                params = self._generate(kind, b, alive_idx)
                draws[kind] += b
                if len(params) == 0:
                    continue
                hits = self._score(kind, params, sub)
                lower, upper = _bounds(hits, n_alive, len(sub))
                for j in np.nonzero(upper >= ctx.tau)[0]:
                    pool.append((kind, params[j], float(lower[j]), False, None))
            if len(pool) > 200:
                pool.sort(key=lambda t: -t[2])
                pool = pool[:200]
        return found

    def _thin_cylinder(self) -> Found | None:
        """A pipe only a few grid cells across, which sampling misses: the normals of a
        window wider than the pipe are smeared (their error is of the order of the angle
        the pipe turns across one cell). Before sampling, on organized scans, a region
        that is elongated and narrow gets a cylinder fitted to all of it (axis: its
        principal direction; circle: a linear fit across), judged by distance alone, and
        kept when it is thin, explains nearly all of the region, stands out of the scene
        (:meth:`Topology.silhouette`) and a plane does not explain it as well."""
        ctx = self.ctx
        pts = self.p
        m = len(pts)
        if not ctx.topo.organized or m < ctx.tau:
            return None
        c0 = pts.mean(axis=0)
        cov = np.einsum("mi,mj->ij", pts - c0, pts - c0) / m
        var, vecs = np.linalg.eigh(cov)
        vt = vecs[:, ::-1].T
        # elongated, and no wider (spread across its axis) than a thin pipe
        if var[2] < 9.0 * var[1] or var[1] > (10.0 * ctx.spacing) ** 2:
            return None
        x, y = (pts - c0) @ vt[1], (pts - c0) @ vt[2]
        circle = circle_kasa(x, y)
        if circle is None:
            return None
        a, b, r = circle
        init = np.concatenate([c0 + a * vt[1] + b * vt[2], vt[0], [r]])
        fit = pts if m <= 2000 else pts[self.rng.choice(m, 2000, replace=False)]
        params = refit_shape("cylinder", init, fit, iters=30)
        if not plausible("cylinder", params, ctx) or not is_thin("cylinder", params, ctx):
            return None
        eps = self.eps
        d, _ = dist_normal("cylinder", params[None], pts, None)
        members = self._component(np.nonzero(d[0] < eps)[0])
        if len(members) < max(ctx.tau, 0.9 * m) or self._coverage(members) < ctx.min_coverage:
            return None
        # a pipe stands out of the scene, its limbs against what lies behind; a strip
        # along a crease between two surfaces that the window smeared does not
        if ctx.topo.silhouette(self.ridx[members], ctx.origin, 2.0 * ctx.topo.cluster_eps) < 0.5:
            return None
        # parsimony as in _simpler: a plane about as good wins (and is left to sampling)
        plane = simple_init("plane", "cylinder", params, pts)
        rp = signed_residual("plane", plane, pts)
        if (np.count_nonzero(np.abs(rp) < eps) >= 0.9 * len(members)
                and root_mean_square(rp) <= 1.25 * root_mean_square(signed_residual("cylinder", params, self.p[members]))):
            return None
        self.alive[members] = False
        self.taken[members] = True
        return Found("cylinder", params, self.ridx[members])

    def _subset(self, alive_idx: np.ndarray) -> np.ndarray:
        if len(alive_idx) <= self.ctx.subset:
            return alive_idx
        return np.sort(self.rng.choice(alive_idx, self.ctx.subset, replace=False))

    def _rescore(self, pool, sub: np.ndarray, n_alive: int):
        out = []
        if len(sub) == 0:
            return out
        for kind in self.ctx.kinds:
            items = [t for t in pool if t[0] == kind]
            if not items:
                continue
            params = np.stack([t[1] for t in items])
            hits = self._score(kind, params, sub)
            lower, upper = _bounds(hits, n_alive, len(sub))
            out.extend((kind, params[j], float(lower[j]), False, None)
                       for j in np.nonzero(upper >= self.ctx.tau)[0])
        return out

    def _prune(self) -> None:
        """Drop alive points in smooth pieces too small to hold a shape."""
        alive = np.nonzero(self.alive)[0]
        if len(alive) == 0:
            return
        keep = self.alive[self.ei] & self.alive[self.ej]
        comp = self.ctx.topo.graph_components(self.ridx[alive], self.ridx[self.ei[keep]], self.ridx[self.ej[keep]])
        counts = np.bincount(comp)
        self.alive[alive[counts[comp] < self.ctx.tau]] = False
