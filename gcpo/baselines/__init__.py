"""Baselines of the paper's comparison that are not GCPO itself (SAC + HER + MEGA)."""

from gcpo.baselines.sac_her_mega import GoalDictNormalizer, MegaGoalCallback, SACHERPolicy, train_sac_her_mega

__all__ = ["GoalDictNormalizer", "MegaGoalCallback", "SACHERPolicy", "train_sac_her_mega"]
