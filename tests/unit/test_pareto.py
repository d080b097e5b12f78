"""The FAE-against-parameters plot and its front."""

from ragstereo.analysis.pareto import pareto_front, plot_pareto


def test_the_front_keeps_only_points_nothing_beats_on_both_axes():
    points = [(100, 1.0), (50, 2.0), (200, 0.5), (120, 1.5), (50, 2.5), (300, 0.5)]
    assert pareto_front(points) == [1, 0, 2]  # (120, 1.5) is beaten by (100, 1.0); (300, 0.5) ties at more size


def test_the_plot_is_written_for_rows_with_sizes_and_skipped_without(tmp_path):
    rows = [{"method": "rag", "params": 700_000, "fae_epe": 0.75, "std": {"fae_epe": 0.02, "params": 10_000}},
            {"method": "expert-gate", "params": 2_400_000, "fae_epe": 0.67},
            {"method": "sgbm (classical)", "params": 0, "fae_epe": 1.2}]
    assert plot_pareto(rows, tmp_path / "pareto.png") and (tmp_path / "pareto.png").stat().st_size > 1000
    assert not plot_pareto(rows[2:], tmp_path / "none.png") and not (tmp_path / "none.png").exists()


def test_labels_of_points_that_crowd_are_stacked_and_lone_ones_stay():
    from ragstereo.analysis.pareto import stacked_labels

    anchors = [(100.0, 50.0), (102.0, 51.0), (104.0, 50.5), (400.0, 50.0), (100.0, 300.0)]
    rise = stacked_labels(anchors, [60.0] * 5, 10.0)
    assert rise[0] == 0 and rise[3] == 0 and rise[4] == 0  # the lowest of the crowd, one far right, one far up
    bottoms = sorted(anchors[i][1] + rise[i] for i in range(3))
    assert all(b - a >= 10.0 - 1e-9 for a, b in zip(bottoms, bottoms[1:]))  # the crowd's labels no longer overlap
