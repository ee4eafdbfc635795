"""Fits hmmlearn's GaussianHMM from the initial parameters our run wrote, and compares.

The same demos (raw integer pixel displacements of the first N demos of the bundled sample), the same model
(10 states, full covariance, left-to-right zeros kept), the same initial parameters (init_params=""), the
same objective: hmmlearn crashes on raw integer pixel steps unless its covariance prior is set, so we set it
to ours — covars_prior = tau * f * I per state and covars_weight = tau + n_features, which makes hmmlearn's
M-step (prior + S) / (covars_weight - n_features + n) equal to ours, (S + tau f I) / (n + tau).
A fixed number of Baum-Welch iterations (tol=0), hmmlearn's faster "scaling" implementation, best of 3.
"""
import json
import sys
import time
import warnings

import numpy as np
from hmmlearn import hmm

warnings.filterwarnings("ignore")
ours = json.load(open(sys.argv[1]))
n, iters = ours["n_states"], ours["iterations"]
seqs = [np.asarray(s, dtype=float) for s in ours["train_sequences"]]
X, lengths = np.concatenate(seqs), [len(s) for s in seqs]
prior = ours["cov_prior_frames"] * ours["cov_prior_floor"] * np.stack([np.eye(2)] * n)


def model():
    m = hmm.GaussianHMM(
        n_components=n,
        covariance_type="full",
        n_iter=iters,
        tol=0,
        init_params="",
        params="stmc",
        implementation="scaling",
        covars_prior=prior,
        covars_weight=ours["cov_prior_frames"] + 2,
    )
    m.startprob_ = np.asarray(ours["start"])
    m.transmat_ = np.asarray(ours["trans"])
    m.means_ = np.asarray(ours["means"])
    m.covars_ = np.asarray(ours["covars"])
    return m


fit_best, fitted = float("inf"), None
for _ in range(3):
    m = model()
    t = time.perf_counter()
    m.fit(X, lengths)
    fit_best = min(fit_best, time.perf_counter() - t)
    fitted = m
ll_per_frame = fitted.score(X, lengths) / len(X)

# Scoring: exactly the sequences our run scored (every demo of the file, cycled to N_SCORE), in one call.
pool = [np.asarray(s, dtype=float) for s in ours["score_pool"]]
score_seqs = [pool[i % len(pool)] for i in range(ours["score_count"])]
SX, SL = np.concatenate(score_seqs), [len(s) for s in score_seqs]
score_best = float("inf")
for _ in range(3):
    t = time.perf_counter()
    fitted.score(SX, SL)
    score_best = min(score_best, time.perf_counter() - t)
# Classification needs each sequence's own log-likelihood: one call per sequence, as a user would write it.
each_best = float("inf")
for _ in range(3):
    t = time.perf_counter()
    lls = [fitted.score(s) for s in score_seqs]
    each_best = min(each_best, time.perf_counter() - t)
assert abs(sum(lls) - ours["ours"]["score_total"]) < 1e-6 * abs(sum(lls)), (sum(lls), ours["ours"]["score_total"])

o = ours["ours"]
h_iter = fit_best / iters
print(f"Baum-Welch: {len(seqs)} sequences, {len(X)} frames, {n} states, full covariance, {iters} iterations")
print(f"  hmmlearn (scaling): {1000 * h_iter:8.3f} ms per iteration, final log-likelihood per frame {ll_per_frame:.6f}")
print(f"  marionette:         {1000 * o['seconds_per_iteration']:8.3f} ms per iteration, final log-likelihood per frame {o['final_log_likelihood_per_frame']:.6f}")
print(f"  speed-up: {h_iter / o['seconds_per_iteration']:.1f}x")
print(f"Scoring {ours['score_count']} sequences:")
print(f"  hmmlearn (scaling): {1000 * each_best:8.2f} ms, one score() per sequence (per-sequence log-likelihoods, as classification needs)")
print(f"  hmmlearn (scaling): {1000 * score_best:8.2f} ms, one score(X, lengths) call for all (only their sum)")
print(f"  marionette:         {1000 * o['score_seconds']:8.2f} ms, log_likelihoods(all): each sequence's log-likelihood ({o['score_frames']} frames)")
print(f"  marionette:         {1000 * o['score_seconds_one_call_each']:8.2f} ms, one log_likelihood() per sequence")
print(f"  speed-up: {each_best / o['score_seconds']:.1f}x per sequence, {score_best / o['score_seconds']:.1f}x against the single call"
      f" (one call each: {each_best / o['score_seconds_one_call_each']:.1f}x)")
print(f"  total log-likelihood: hmmlearn {sum(lls):.6f}, marionette {o['score_total']:.6f}")
