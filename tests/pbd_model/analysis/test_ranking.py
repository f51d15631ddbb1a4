import numpy as np

from pbd_model.analysis import rank_within_groups, tie_sizes, top_k_hits


def test_a_tie_is_broken_by_the_next_key_then_input_order():
    group = ["t1", "t1", "t1", "t2", "t2"]
    s_o = [100.0, 100.0, 50.0, 10.0, 90.0]
    s_d = [0.2, 0.9, 5.0, 0.0, 0.0]
    rank = rank_within_groups(group, s_o, (s_d,))
    assert rank.tolist() == [2, 1, 3, 2, 1]
    assert rank_within_groups(group, s_o).tolist() == [1, 2, 3, 2, 1]


def test_random_tie_break_is_a_permutation_and_depends_on_the_generator():
    group = np.zeros(6, int)
    score = np.ones(6)
    seen = {tuple(rank_within_groups(group, score, rng=np.random.default_rng(s))) for s in range(10)}
    assert all(sorted(r) == [1, 2, 3, 4, 5, 6] for r in seen)
    assert len(seen) > 1


def test_nan_scores_rank_last():
    rank = rank_within_groups([0, 0, 0], [np.nan, 1.0, 2.0])
    assert rank.tolist() == [3, 2, 1]


def test_tie_sizes_and_top_k_hits():
    group = [0, 0, 0, 1, 1]
    assert tie_sizes(group, [1, 1, 2, 1, 3]).tolist() == [2, 2, 1, 1, 1]
    rank = [1, 2, 3, 2, 1]
    success = [False, True, False, True, False]
    assert top_k_hits(group, rank, success, 1).tolist() == [False, False]
    assert top_k_hits(group, rank, success, 2).tolist() == [True, True]
