"""Candidates for the self-setting learner, measured against the suite record
(``bench/results/peers_suite.json``): each candidate's untuned run (20 evaluation seeds, the
suite's programs, 100 updates) over the record's best tuned pi2jax variant and best tuned
peer, per task and budget; the last column is the candidate's own tuned run (sigma_0 from
the grid per budget) over the record's best tuned pi2jax variant::

    python bench/self_setting_candidates.py viapoint,via3d base:pibb:csa sw10w:mix:csa:w::s10

A candidate is ``name:weighting:covariance[:spread[:rate[:extra[:reach]]]]``:

* ``covariance=race``: trials alternately at sqrt(spread) and 1/sqrt(spread) times the
  current standard deviations; the step size moves by ``rate`` times the probability-weighted
  (total-cost) mean of the trials' realised log levels (unbiased at random); ``extra=1``
  also re-estimates the diagonal covariance (rate 0.3);
* ``spread=w`` with ``covariance=csa``: CSA's step for PI²'s per-step update whitened by its
  covariance when the probabilities do not depend on the noise;
* ``weighting=mix``: ``extra`` a number: (1 - a) PI² + a PI^BB steps; ``extra=sN``: PI²
  weighting (mean and covariance) for the first N updates, then PI^BB;
* ``reach``: the start as a fraction of the motion's extent (0.1: the DMP scale).

Measurement code: the hooks it sets (``RACE_*``, ``CSA_WHITEN``, ``MIX_*``, ``SWITCH_AFTER``)
exist only in the commit that adds this script.
"""
import functools
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import numpy as np
import peers
from pi2jax import config as config_lib, exploration
from pi2jax.learners import path_integral as pi
rec = json.load(open(os.path.join(HERE, 'results', 'peers_suite.json')))
tasks = sys.argv[1].split(',')
variants = sys.argv[2:]
peers._register_suite_tasks()
at = [10, 30, 100]; sig = [5., 20., 80., 320.]
seeds, tune = np.arange(20), 10_000 + np.arange(10)
orig = exploration.dmp_noise
tuned_self = True
for t in tasks:
    exp = config_lib.build(config_lib.load(os.path.join(HERE, '..', 'configs', 'viapoint.yaml'), peers.SUITE[t][1]))
    ms = rec['tasks'][t]['methods']
    ours_l = [l for l in ms if not (l.startswith('pycma') or l.startswith('evosax'))]
    bestours = {u: min(ms[l]['tuned'][str(u)]['mean'] for l in ours_l) for u in at}
    bestpeer = {u: min(ms[l]['tuned'][str(u)]['mean'] for l in ms if l not in ours_l) for u in at}
    for v in variants:
        f = v.split(':')
        name, wt, cov, spread, rate, reest, reach = (f + [None] * 7)[:7]
        exploration.RACE_SPREAD = float(spread) if spread not in (None, '', 'w') else 2.0
        pi.RACE_RATE = float(rate or 1.0)
        pi.RACE_REESTIMATE = reest == "1" and wt != "mix"; pi.CSA_WHITEN = (spread == 'w'); pi.MIX_ALPHA = float(reest) if wt == 'mix' and reest and not reest.startswith('s') else 0.5; pi.SWITCH_AFTER = int(reest[1:]) if reest and reest.startswith('s') else 0
        exploration.dmp_noise = functools.partial(orig, reach=float(reach or 0.1))
        peers._PROGRAMS.clear()
        kw = dict(weighting=wt, covariance=cov)
        if cov in ("csa", "csabb", "diagonal", "levels") or reest == "1":
            kw["covariance_rate"] = 0.3
        peers.SUITE_PI2JAX['x'] = ('x', kw)
        peers.SELF_SETTING = ('x',)
        t0 = time.time()
        sg = sig if tuned_self else []
        r = peers.suite_sessions('x', exp, sg if sg else sig[:1], tune[:1] if not sg else tune, seeds, 100)
        c = r['untuned']
        m = {u: peers._finite_mean(c[:, u - 1]) for u in at}
        tun = {}
        for u in at:
            tt = peers._finite_mean(r['grid_tune'][:, :, u - 1], axis=1); b = int(np.argmin(tt))
            tun[u] = peers._finite_mean(r['grid_eval'][b, :, u - 1])
        print(f"| {t} | {name} | {r['untuned_sigma']:.3g} | " + " | ".join(f"{m[u]:.4g} ({m[u]/bestours[u]:.2f})" for u in at)
              + " | " + " | ".join(f"{m[u]/bestpeer[u]:.2f}" for u in at)
              + " | " + (" ".join(f"{tun[u]/bestours[u]:.2f}" for u in at) if tuned_self else "-") + f" | {time.time()-t0:.0f}s", flush=True)
