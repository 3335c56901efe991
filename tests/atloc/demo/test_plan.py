"""The demo's plan from measured throughput: fitted in advance, never cut, honest about slow machines."""

import math

import pytest
import torch

from atloc.demo.plan import BUDGET_MINUTES, IMAGES_MOST, IMAGES_NEEDED, plan_demo

FRAMES = 960  # the default street's four training laps, whole batches of 32
NEEDED_EPOCHS = math.ceil(IMAGES_NEEDED / FRAMES)


def plan(ips, **kw):
    return plan_demo(ips, FRAMES, elapsed_s=30.0, eval_frames=384, cpu="test CPU", precision="fp32", **kw)


def test_a_fast_machine_trains_what_fits_in_the_budget():
    p = plan(110.0)
    assert p.reaches_target and not p.notes
    assert NEEDED_EPOCHS <= p.epochs <= IMAGES_MOST // FRAMES
    assert p.total_s <= 60 * BUDGET_MINUTES
    # one more epoch would not have fitted (or the plan is at the most that helps)
    more = plan_demo(110.0, FRAMES, 30.0, 384, "x", "fp32", epochs=p.epochs + 1)
    assert more.total_s > 60 * BUDGET_MINUTES or p.epochs == IMAGES_MOST // FRAMES
    assert p.images_per_model == p.epochs * FRAMES
    assert p.train_s_per_model == pytest.approx(p.images_per_model / 110.0)


def test_a_very_fast_machine_stops_at_the_most_that_helps():
    assert plan(5000.0).epochs == IMAGES_MOST // FRAMES


def test_a_slow_machine_runs_the_plan_that_reaches_the_target_and_says_so():
    p = plan(20.0)
    assert p.epochs == NEEDED_EPOCHS and p.reaches_target
    assert p.total_s > 60 * BUDGET_MINUTES
    assert len(p.notes) == 1 and "more than 10" in p.notes[0] and "--max-minutes" in p.notes[0]
    assert f"{p.total_s / 60:.1f} min" in p.notes[0] and "20 images/s" in p.notes[0]
    assert p.summary().startswith("plan: test CPU, fp32, 20 training images/s measured")


def test_max_minutes_fits_the_cap_and_warns():
    p = plan(20.0, max_minutes=6)
    assert p.epochs < NEEDED_EPOCHS and not p.reaches_target and p.total_s <= 6 * 60
    assert "may be missed" in p.notes[0]


def test_max_images_caps_each_model():
    p = plan(110.0, max_images=7000)
    assert p.images_per_model == (7000 // FRAMES) * FRAMES <= 7000
    p = plan(110.0, max_images=3000)
    assert p.epochs == 3 and not p.reaches_target and "--max-images 3000" in p.notes[-1]


def test_fixed_epochs_and_bad_input():
    assert plan(110.0, epochs=2).epochs == 2
    with pytest.raises(ValueError):
        plan(0.0)


def test_the_explain_outputs_are_planned_inside_the_budget():
    without = plan(60.0)  # a machine whose epochs the budget limits
    with_explain = plan(60.0, explain_frames=2000, saliency_frames=480)
    assert without.explain_s == 0 and with_explain.explain_s > 0
    assert with_explain.total_s <= 60 * BUDGET_MINUTES  # still fits: fewer epochs instead
    assert with_explain.epochs < without.epochs
    # the estimate: fixed cost plus forward passes at EVAL_SPEEDUP x and backward passes at 1 x the training rate
    from atloc.demo.plan import EVAL_SPEEDUP, EXPLAIN_FIXED_S

    assert with_explain.explain_s == pytest.approx(EXPLAIN_FIXED_S + 2 * (2000 / (EVAL_SPEEDUP * 60) + 480 / 60))
    assert "for the explain outputs" in with_explain.summary()


@pytest.mark.parametrize("ips,explain,planned", [(5000.0, "auto", True), (2.0, "auto", False), (2.0, "on", True),
                                                 (5000.0, "off", False)])
def test_make_plan_keeps_the_explain_outputs_only_where_they_fit(tiny_street, monkeypatch, ips, explain, planned):
    import atloc.train.throughput as throughput
    from atloc.demo.config import DemoConfig
    from atloc.demo.run import make_plan

    monkeypatch.setattr(throughput, "measure_train_throughput", lambda *a, **k: ips)
    cfg = DemoConfig(data=tiny_street, explain=explain, batch_size=8, resize=48, crop_size=32)
    plan = make_plan(cfg, elapsed_s=0.0)
    assert (plan.explain_s > 0) == planned
    if explain == "auto" and not planned:  # too slow for both: training first, and the plan says what to run after
        assert any("atloc explain demo" in n and "atloc view rerun" in n for n in plan.notes)


def test_two_models_at_once_take_half_the_training_time():
    one, two = plan(20.0, epochs=10), plan(20.0, epochs=10, at_once=2)
    train_s = 10 * FRAMES / 20.0  # one model's epochs
    assert one.total_s - two.total_s == pytest.approx(train_s)  # the second model trains beside the first
    assert two.at_once == 2 and "2 models at once" in two.summary() and "at once" not in one.summary()
    # and the budget fits about twice the epochs at the same per-model rate
    assert plan(40.0, at_once=2).epochs >= 2 * plan(40.0).epochs - 1


@pytest.mark.parametrize("full,shared,at_once", [(30.0, 24.0, 2), (60.0, 24.0, 1)])
def test_make_plan_trains_both_models_at_once_only_where_that_is_faster(tiny_street, monkeypatch, full, shared,
                                                                       at_once):
    import atloc.train.throughput as throughput
    from atloc.demo.config import DemoConfig
    from atloc.demo.run import make_plan

    asked = []

    def measured(*args, threads=None, **kw):
        asked.append(threads)
        return full if threads is None else shared

    monkeypatch.setattr(throughput, "measure_train_throughput", measured)
    monkeypatch.setattr(torch, "get_num_threads", lambda: 2)
    plan = make_plan(DemoConfig(data=tiny_street, explain="off", batch_size=8, resize=48, crop_size=32), 0.0)
    assert asked == [None, 1]  # every thread, then a model's share of two
    assert plan.at_once == at_once and plan.images_per_s == (shared if at_once == 2 else full)
