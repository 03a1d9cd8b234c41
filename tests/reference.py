"""Loop-by-loop NumPy transcriptions of the paper's equations, independent of pi2jax.

Written straight from the paper's text with explicit loops and the full basis vector of
Eq. 2 (amplitude and phase included), as the trusted reference for the JAX code.
"""

from __future__ import annotations

import numpy as np


def kernels(s, c, h):
    """Eq. 3 for one phase value: w_j = exp(-0.5 h_j (s - c_j)^2)."""
    return np.array([np.exp(-0.5 * h[j] * (s - c[j]) ** 2) for j in range(len(c))])


def basis_vector(s, c, h, x0_d, g_d):
    """Eq. 2 for one dimension: [g_t]_j = w_j s / sum_k w_k (g - x0)."""
    w = kernels(s, c, h)
    return np.array([w[j] * s / np.sum(w) * (g_d - x0_d) for j in range(len(c))])


def dmp_integrate(x0, g, theta, c, h, tau, dt, n, alpha, beta, alpha_s):
    """Eq. 1-4 with semi-implicit Euler, one dimension at a time; returns x [T, D], a [T, D]."""
    D = len(x0)
    xs, accs = np.zeros((n, D)), np.zeros((n, D))
    for d in range(D):
        x, v, s = x0[d], 0.0, 1.0
        for i in range(n):
            gt = basis_vector(s, c, h, x0[d], g[d])
            f = float(np.dot(gt, theta[d]))
            a = (alpha * (beta * (g[d] - x) - tau * v) + f) / tau**2
            xs[i, d], accs[i, d] = x, a
            v = v + dt * a
            x = x + dt * v
            s = s * np.exp(-alpha_s * dt / tau)
    return xs, accs


def projection(gt, R):
    """M_t = R^-1 g_t g_t^T / (g_t^T R^-1 g_t)  (Eq. 7)."""
    Rinv = np.linalg.inv(R)
    return Rinv @ np.outer(gt, gt) / (gt @ Rinv @ gt)


def cost_to_go(r, phi, theta, eps, G, R):
    """Eq. 7 for one primitive.

    r [K, T], phi [K], theta [D, B], eps [K, D, B], G [T, D, B] basis vectors, R [B, B].
    Returns S [K, T].
    """
    K, N = r.shape
    D = theta.shape[0]
    S = np.zeros((K, N))
    for k in range(K):
        for i in range(N):
            total = phi[k]
            for j in range(i, N):
                total += r[k, j]
                for d in range(D):
                    M = projection(G[j, d], R)
                    Theta = theta[d] + M @ eps[k, d]
                    total += 0.5 * Theta @ R @ Theta
            S[k, i] = total
    return S


def probabilities(S, h=10.0, lam=None):
    """Eq. 8 per column; normalised exponent with eliteness h unless lam is given."""
    K, N = S.shape
    P = np.zeros((K, N))
    for i in range(N):
        col = S[:, i]
        lo, hi = col.min(), col.max()
        e = np.zeros(K)
        for k in range(K):
            if lam is None:
                e[k] = np.exp(-h * (col[k] - lo) / (hi - lo)) if hi > lo else 1.0
            else:
                e[k] = np.exp(-col[k] / lam)
        P[:, i] = e / e.sum()
    return P


def shape_update(P, eps, G, R, w):
    """Eq. 9-10: P [K, T], eps [K, D, B], G [T, D, B], R [B, B], w [T, B] -> delta theta [D, B]."""
    K, N = P.shape
    D, B = eps.shape[1:]
    dtheta_t = np.zeros((N, D, B))
    for i in range(N):
        for k in range(K):
            for d in range(D):
                dtheta_t[i, d] += P[k, i] * projection(G[i, d], R) @ eps[k, d]
    out = np.zeros((D, B))
    for d in range(D):
        for j in range(B):
            num = sum((N - i) * w[i, j] * dtheta_t[i, d, j] for i in range(N))
            den = sum(w[m, j] * (N - m) for m in range(N))  # Eq. 10: l in the paper
            out[d, j] = num / den
    return out


def goal_update(P0, eps_g):
    """Eq. 15: delta g = sum_k P_k eps^g_k."""
    out = np.zeros(eps_g.shape[1])
    for k in range(len(P0)):
        out += P0[k] * eps_g[k]
    return out


def sequence_cost_to_go(S0):
    """Eq. 17/19: S(Pi_d) = sum_{j >= d} S(tau^j_0); S0 [K, P]."""
    K, P = S0.shape
    out = np.zeros((K, P))
    for k in range(K):
        for d in range(P):
            out[k, d] = sum(S0[k, j] for j in range(d, P))
    return out


def pi2seq_update(theta, goal, x0, eps_theta, eps_goal, r, phi, c, h, s, R, strategy, elite=10.0, lam=None):
    """A whole PI² / PI²SEQ update for P primitives (Eq. 7-11, 14-16, 17-22).

    theta [P, D, B], goal [P, D], x0 [D] start of the sequence, eps_theta [K, P, D, B],
    eps_goal [K, P, D], r [K, P, T], phi [K, P], s [T] phase. Returns (theta', goal').
    """
    K, P, N = r.shape
    D, B = theta.shape[1:]
    starts = [x0] + [goal[p] for p in range(P - 1)]
    w = np.array([kernels(s[i], c, h) for i in range(N)])
    new_theta, new_goal = theta.copy(), goal.copy()
    S0 = np.zeros((K, P))
    for p in range(P):
        # basis vectors with the mean goal; M_t does not depend on the amplitude (g - x0)
        G = np.array([[basis_vector(s[i], c, h, starts[p][d], goal[p, d]) for d in range(D)] for i in range(N)])
        S = cost_to_go(r[:, p], phi[:, p], theta[p], eps_theta[:, p], G, R)
        S0[:, p] = S[:, 0]
        if strategy in ("shape", "greedy", "sequence"):
            Pt = probabilities(S, elite, lam)
            new_theta[p] = theta[p] + shape_update(Pt, eps_theta[:, p], G, R, w)
    if strategy in ("goal", "greedy", "sequence"):
        Sg = S0 if strategy == "greedy" else sequence_cost_to_go(S0)
        Pg = probabilities(Sg, elite, lam)
        for p in range(P):
            new_goal[p] = goal[p] + goal_update(Pg[:, p], eps_goal[:, p])
    return new_theta, new_goal


# ---------------------------------------------------------------------------------------------
# Beyond the paper: PI^BB (Stulp & Sigaud 2013) and covariance matrix adaptation (PI²-CMA,
# Stulp & Sigaud 2012; dmpbbo's UpdaterCovarAdaptation), transcribed loop by loop.


def pibb_update(P0, eps):
    """PI^BB: delta theta = sum_k P_k eps_k; P0 [K], eps [K, ...]."""
    out = np.zeros(eps.shape[1:])
    for k in range(len(P0)):
        out = out + P0[k] * eps[k]
    return out


def pi2_cma_covariance(P, eps):
    """PI²-CMA: Sigma_ti = sum_k P_k,ti eps_k eps_k^T, Sigma = sum_i (N - i) Sigma_ti / sum_l (N - l).

    P [K, T] (T = 1: per-trial weights), eps [K, B] for one DMP dimension. Returns [B, B].
    """
    K, N = P.shape
    B = eps.shape[1]
    num, den = np.zeros((B, B)), 0.0
    for i in range(N):
        sigma_i = np.zeros((B, B))
        for k in range(K):
            for a in range(B):
                for b in range(B):
                    sigma_i[a, b] += P[k, i] * eps[k, a] * eps[k, b]
        num += (N - i) * sigma_i
        den += N - i
    return num / den


def covariance_adaptation(C_old, C_new, C_init, rate, diag_only, low, high):
    """dmpbbo's UpdaterCovarAdaptation after the estimate: diagonal only, low-pass filter,
    diagonal bounded to [low^2, high^2] C_init (raised below; above, the row and column
    scaled by sqrt(cap / C_ii) so that the matrix stays positive semi-definite)."""
    C = np.array(C_new, dtype=float)
    B = C.shape[0]
    if diag_only:
        C = np.diag(np.diag(C))
    C = (1 - rate) * C_old + rate * C
    for i in range(B):
        if C[i, i] < low**2 * C_init[i, i]:
            C[i, i] = low**2 * C_init[i, i]
    if high is not None:
        s = np.ones(B)
        for i in range(B):
            cap = high**2 * C_init[i, i]
            if C[i, i] > cap:
                s[i] = np.sqrt(cap / C[i, i])
        for i in range(B):
            for j in range(B):
                C[i, j] *= s[i] * s[j]
    return C


def pibb_seq_update(theta, goal, x0, eps_theta, eps_goal, r, phi, c, h, s, R, strategy, elite=10.0):
    """A whole PI^BB update for P primitives: each primitive's shape from the probabilities of
    its own total cost S(tau_0) (Eq. 7 at t = 0, Eq. 8), theta + sum_k P_k eps_k; goals as
    in PI² (Eq. 14-16 / 17-22). Also returns the probabilities (shape [K, P], goal [K, P])."""
    K, P, N = r.shape
    D, B = theta.shape[1:]
    starts = [x0] + [goal[p] for p in range(P - 1)]
    new_theta, new_goal = theta.copy(), goal.copy()
    S0 = np.zeros((K, P))
    for p in range(P):
        G = np.array([[basis_vector(s[i], c, h, starts[p][d], goal[p, d]) for d in range(D)] for i in range(N)])
        S0[:, p] = cost_to_go(r[:, p], phi[:, p], theta[p], eps_theta[:, p], G, R)[:, 0]
    Ps = probabilities(S0, elite)
    if strategy in ("shape", "greedy", "sequence"):
        for p in range(P):
            new_theta[p] = theta[p] + pibb_update(Ps[:, p], eps_theta[:, p])
    Sg = S0 if strategy == "greedy" else sequence_cost_to_go(S0)
    Pg = probabilities(Sg, elite)
    if strategy in ("goal", "greedy", "sequence"):
        for p in range(P):
            new_goal[p] = goal[p] + goal_update(Pg[:, p], eps_goal[:, p])
    return new_theta, new_goal, Ps, Pg


def per_step_probabilities(theta, goal, x0, eps_theta, r, phi, c, h, s, R, elite=10.0):
    """Eq. 7-8 per primitive: P(tau_i) [P, K, T] of the shape update of each primitive."""
    K, P, N = r.shape
    D = theta.shape[1]
    starts = [x0] + [goal[p] for p in range(P - 1)]
    out = np.zeros((P, K, N))
    for p in range(P):
        G = np.array([[basis_vector(s[i], c, h, starts[p][d], goal[p, d]) for d in range(D)] for i in range(N)])
        out[p] = probabilities(cost_to_go(r[:, p], phi[:, p], theta[p], eps_theta[:, p], G, R), elite)
    return out
