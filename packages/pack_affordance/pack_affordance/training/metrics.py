"""Binary classification metrics of predicted affordances against trial outcomes."""

from __future__ import annotations

import numpy as np


def average_precision(scores: np.ndarray, labels: np.ndarray) -> float:
    """Area under the precision-recall curve as the mean precision at each positive (ties grouped)."""
    labels = np.asarray(labels, bool)
    if not labels.any():
        return float("nan")
    order = np.argsort(-np.asarray(scores), kind="stable")
    s, y = np.asarray(scores)[order], labels[order]
    tp = np.cumsum(y)
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]  # end of each group of tied scores
    precision = tp[last] / (last + 1)
    recall_gain = np.diff(np.r_[0, tp[last]]) / labels.sum()
    return float((precision * recall_gain).sum())


def binary_metrics(scores: np.ndarray, labels: np.ndarray, threshold: float = 0.5) -> dict[str, float]:
    """Accuracy, precision, recall, F1 at the threshold; average precision; the best F1 over thresholds."""
    scores = np.asarray(scores, np.float64)
    labels = np.asarray(labels, bool)
    pred = scores >= threshold
    tp = float((pred & labels).sum())
    fp = float((pred & ~labels).sum())
    fn = float((~pred & labels).sum())
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    best_f1, best_t = 0.0, threshold
    if labels.any():
        order = np.argsort(-scores, kind="stable")
        tps = np.cumsum(labels[order])
        f1s = 2 * tps / (np.arange(1, len(scores) + 1) + labels.sum())
        i = int(np.argmax(f1s))
        best_f1, best_t = float(f1s[i]), float(scores[order][i])
    return {
        "accuracy": float((pred == labels).mean()) if len(labels) else float("nan"),
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "ap": average_precision(scores, labels),
        "best_f1": best_f1,
        "best_threshold": best_t,
        "positive_rate": float(labels.mean()) if len(labels) else float("nan"),
        "count": int(len(labels)),
    }
