"""The frontier test: for every straight speed an RTG that flies no slower and no less safely; and its figure."""

from learning.frontier import frontier_claim, plot_frontier


def _row(time_s, clearance, obs=2.0):
    return {"flight_time_s": time_s, "mean_clearance_m": clearance, "obs_count": obs}


def _summary(dt, straight):
    s = {f"dt@{r:g}": {"grid": _row(*v), "random": _row(*v)} for r, v in dt.items()}
    s.update({f"straight@{k:g}": {"grid": _row(*v), "random": _row(*v)} for k, v in straight.items()})
    s["ego"] = {"grid": _row(40.0, 1.0), "random": _row(40.0, 1.0)}
    return s


def test_each_straight_speed_needs_an_rtg_no_slower_and_no_closer():
    dt = {10: (50.0, 1.2), 16: (30.0, 0.8)}
    claim = frontier_claim(_summary(dt, {0.6: (52.0, 1.1), 1.2: (31.0, 0.7)}), "grid")
    assert claim["holds"] is True and claim["measured"] == "0.6 m/s: RTG 10, 1.2 m/s: RTG 16"
    # straight at 1.0 m/s: 40 s at 1.0 m: the slow RTG is slower, the fast one closer
    claim = frontier_claim(_summary(dt, {0.6: (52.0, 1.1), 1.0: (40.0, 1.0)}), "grid")
    assert claim["holds"] is False and "1 m/s: none" in claim["measured"]


def test_in_random_worlds_the_obstacle_count_counts_too():
    s = _summary({10: (50.0, 1.2, 3.0)}, {0.6: (52.0, 1.1, 2.0)})
    assert frontier_claim(s, "grid")["holds"] is True
    assert frontier_claim(s, "random")["holds"] is False  # more obstacles within 0.5 m than the baseline


def test_a_row_without_successful_flights_places_nothing():
    s = _summary({10: (None, None)}, {0.6: (52.0, 1.1)})
    assert frontier_claim(s, "grid")["holds"] is False
    assert frontier_claim({"ego": s["ego"]}, "grid") is None  # neither series flown


def test_the_figure_has_a_panel_per_safety_measure(tmp_path):
    from PIL import Image

    s = _summary({10: (50.0, 1.2), 13: (40.0, 1.0), 16: (30.0, 0.8)}, {0.6: (52.0, 1.1), 1.2: (31.0, 0.7)})
    grid, random = tmp_path / "g.png", tmp_path / "r.png"
    assert plot_frontier(s, "grid", ("ego", "vigo"), grid) and plot_frontier(s, "random", ("ego",), random)
    assert Image.open(random).size[0] > 1.8 * Image.open(grid).size[0]  # two panels beside each other
    assert not plot_frontier({}, "grid", ("ego",), tmp_path / "none.png") and not (tmp_path / "none.png").exists()
