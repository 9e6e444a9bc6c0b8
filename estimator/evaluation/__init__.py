"""Evaluation of the estimator and the paper's baselines: tables, figures, BOP results.

Every method is a ``PoseEstimator`` (:func:`make_methods`) called the same way on the same
pairs, read as ``View`` objects at their native size.

===============  ==============================================================
``methods``      :data:`METHODS`, :func:`make_methods`
``config``       :class:`EvalConfig`
``splits``       the BOP splits read: objects, models, render info, pairs
``results``      :class:`PairResult`, BOP results CSVs
``run``          :func:`evaluate_split`, :func:`run_evaluation`
``tables``       Table I-III (:class:`Table`)
``figures``      Fig. 4 (accuracy vs occlusion / baseline), Fig. 5 (hard cases)
``intervals``    bootstrap intervals over scenes, paired differences
``compare``      two evaluations on their shared pairs
``selection``    a choice among evaluations, cross-validated over groups of pairs
===============  ==============================================================
"""

from estimator.evaluation.config import EvalConfig
from estimator.evaluation.figures import (
    HardCase,
    binned_accuracy,
    hard_cases,
    plot_accuracy_vs,
    plot_hard_cases,
)
from estimator.evaluation.methods import METHODS, make_methods
from estimator.evaluation.results import PairResult, bop_method_name, write_bop_results
from estimator.evaluation.run import EvalReport, SplitRun, evaluate_split, run_evaluation
from estimator.evaluation.splits import SplitPairs, dataset_obj_ids, read_render_info
from estimator.evaluation.tables import Table, accuracy_table, coarse_fine_table, keypoint_table

__all__ = [
    "METHODS",
    "EvalConfig",
    "EvalReport",
    "HardCase",
    "PairResult",
    "SplitPairs",
    "SplitRun",
    "Table",
    "accuracy_table",
    "binned_accuracy",
    "bop_method_name",
    "coarse_fine_table",
    "dataset_obj_ids",
    "evaluate_split",
    "hard_cases",
    "keypoint_table",
    "make_methods",
    "plot_accuracy_vs",
    "plot_hard_cases",
    "read_render_info",
    "run_evaluation",
    "write_bop_results",
]
