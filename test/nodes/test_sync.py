"""The sample synchroniser of the EKF node (ROS-free): release rules, bounds, counters."""
import math

import numpy as np
import pytest

from vehicle_estimator import interface as I
from vehicle_estimator.nodes.sync import InputHold, StampSynchronizer, sample_inputs

A, B, C = '/a', '/b', '/c'
MS = 1_000_000


def make(**kw):
    opts = dict(tolerance_ns=0, timeout=0.1, max_pending=5, topic_timeout=0.5)
    opts.update(kw)
    return StampSynchronizer((A, B, C), **opts)


def stamps(samples):
    return [s.stamp for s in samples]


def test_complete_sample_is_released_when_its_last_message_arrives():
    s = make()
    assert s.add(A, 20 * MS, 'a', now=0.0) == []
    assert s.add(B, 20 * MS, 'b', now=0.001) == []
    out = s.add(C, 20 * MS, 'c', now=0.002)
    assert stamps(out) == [20 * MS] and out[0].complete and out[0].reason == 'complete'
    assert out[0].messages == {A: 'a', B: 'b', C: 'c'}
    assert s.pending == 0 and s.counters.released == 1 and s.counters.incomplete == 0


def test_a_newer_complete_sample_waits_for_an_older_incomplete_one_until_its_timeout():
    s = make(timeout=0.1)
    s.add(A, 0, 'a0', now=0.0)
    s.add(B, 0, 'b0', now=0.0)            # C of stamp 0 lost
    for t in (A, B):
        s.add(t, 20 * MS, t, now=0.02)
    assert s.add(C, 20 * MS, 'c1', now=0.02) == []         # in stamp order: 0 first
    out = s.poll(0.1)
    assert stamps(out) == [0, 20 * MS]
    assert out[0].missing == (C,) and out[0].reason == 'timeout' and out[1].complete
    assert s.counters.incomplete == 1


def test_out_of_order_messages_within_the_window_are_reordered():
    s2 = make(timeout=0.1)
    s2.add(A, 0, 'a0', now=0.0)                              # sample 0 opened first ...
    for t in (A, B, C):                                      # ... sample 1 completes before it
        assert s2.add(t, 20 * MS, t + '1', now=0.01) == []
    out = s2.add(C, 0, 'c0', now=0.02) + s2.add(B, 0, 'b0', now=0.03)   # sample 0's rest, reversed
    assert stamps(out) == [0, 20 * MS] and all(x.complete for x in out)
    assert out[0].messages == {A: 'a0', B: 'b0', C: 'c0'}
    assert s2.counters.late == 0 and s2.counters.timeouts == 0 and s2.counters.out_of_order == 0


def test_a_message_older_than_every_pending_sample_opens_its_own_and_goes_first():
    s = make(timeout=0.1)
    for t in (A, B):
        s.add(t, 20 * MS, t, now=0.0)
    for t in (A, B):
        s.add(t, 0, t, now=0.01)                             # the older stamp arrives second
    out = s.add(C, 0, 'c0', now=0.01) + s.add(C, 20 * MS, 'c1', now=0.01)
    assert stamps(out) == [0, 20 * MS]


def test_timeout_releases_an_incomplete_sample():
    s = make(timeout=0.1)
    s.add(A, 0, 'a', now=0.0)
    assert s.poll(0.05) == []
    out = s.poll(0.11)
    assert stamps(out) == [0] and out[0].missing == (B, C) and out[0].reason == 'timeout'
    assert s.counters.timeouts == 1


def feed(s, k, topics, dt=0.02, t0=0.0):
    """Sample k of ``topics`` arriving at receive time t0 + k dt; the samples released."""
    now = t0 + k * dt
    return [x for t in topics for x in s.add(t, k * 20 * MS, t, now=now)] + s.poll(now)


def test_a_dead_topic_delays_samples_for_topic_timeout_then_is_no_longer_awaited():
    s = make(timeout=0.1, topic_timeout=0.3, max_pending=100)
    for k in range(3):
        assert stamps(feed(s, k, (A, B, C))) == [k * 20 * MS]
    released = []
    for k in range(3, 40):                  # C dies at k = 3
        released += [(k, x) for x in feed(s, k, (A, B))]
    assert [x.stamp for _, x in released] == [k * 20 * MS for k in range(3, 40)]
    assert all(x.missing == (C,) for _, x in released)
    delay = {x.stamp // (20 * MS): k - x.stamp // (20 * MS) for k, x in released}
    # samples of the first topic_timeout wait for C (at most timeout = 5 samples, +1 for rounding
    # of the receive times), later ones not at all
    assert max(delay.values()) <= 6 and delay[3] >= 5 and all(delay[k] == 0 for k in range(20, 40))
    assert s.awaited(39 * 0.02) == (A, B)


def test_after_a_pause_of_every_topic_the_next_sample_waits_for_all_of_them():
    s = make(timeout=0.1, topic_timeout=0.3)
    for k in range(3):
        feed(s, k, (A, B, C))
    assert feed(s, 3, (A,), t0=5.0) == []            # 5 s of silence, then A first
    out = feed(s, 3, (B, C), t0=5.0)
    assert stamps(out) == [60 * MS] and out[0].complete


def test_a_topic_never_heard_of_is_awaited_only_for_topic_timeout():
    s = make(timeout=0.25, topic_timeout=0.3, max_pending=100)
    released = []
    for k in range(30):                               # C never comes
        released += [(k, x) for x in feed(s, k, (A, B))]
    assert [x.stamp for _, x in released] == [k * 20 * MS for k in range(30)]
    assert all(x.missing == (C,) for _, x in released)
    # from receive time 0.3 s (sample 15) on, C is not awaited: no delay
    delay = {x.stamp // (20 * MS): k - x.stamp // (20 * MS) for k, x in released}
    assert all(delay[k] == 0 for k in range(15, 30)) and max(delay.values()) <= 13


def test_with_the_period_a_complete_sample_after_a_gap_waits_for_the_one_in_between():
    s = make(timeout=0.1, period_ns=20 * MS)
    for t in (A, B, C):
        s.add(t, 0, t, now=0.0)
    for t in (A, B, C):                                      # sample 2 before sample 1 (swapped)
        assert s.add(t, 40 * MS, t, now=0.01) == []
    out = [x for t in (A, B, C) for x in s.add(t, 20 * MS, t, now=0.02)]
    assert stamps(out) == [20 * MS, 40 * MS] and all(x.complete for x in out)
    assert s.counters.out_of_order == 1 and s.counters.gap_waits == 1 and s.counters.late == 0
    for t in (A, B, C):                                      # sample 3 lost: sample 4 waits timeout
        assert s.add(t, 80 * MS, t, now=0.03) == []
    assert s.poll(0.12) == []
    out = s.poll(0.13)
    assert stamps(out) == [80 * MS] and out[0].complete and s.counters.gap_waits == 2


def test_late_messages_are_dropped_and_counted():
    s = make()
    for t in (A, B):
        s.add(t, 20 * MS, t, now=0.0)
    assert stamps(s.poll(0.2)) == [20 * MS]                  # timed out without C
    assert s.add(C, 20 * MS, 'late', now=0.21) == []        # its sample is gone: late
    assert s.add(A, 0, 'older', now=0.21) == []             # older than the last release: late
    assert s.counters.late == 2 and s.counters.duplicates == 0 and s.pending == 0


def test_duplicates_are_dropped_and_counted_the_first_copy_is_kept():
    s = make()
    for t in (A, B, C):
        s.add(t, 20 * MS, t, now=0.0)
    assert s.add(A, 20 * MS, 'again', now=0.01) == []       # already released: a duplicate
    s.add(A, 40 * MS, 'first', now=0.02)
    s.add(A, 40 * MS, 'second', now=0.02)                   # pending: a duplicate
    s.add(B, 40 * MS, 'b', now=0.02)
    out = s.add(C, 40 * MS, 'c', now=0.02)
    assert s.counters.duplicates == 2 and s.counters.late == 0
    assert out[0].messages[A] == 'first'
    assert s.counters.released == 2


def test_a_backwards_time_jump_resets_and_marks_the_first_sample_after_it():
    s = make(timeout=0.1, jump_threshold=1.0, max_pending=100)
    for k in range(100):                                     # 2 s of samples
        feed(s, k, (A, B, C))
    s.add(A, 100 * 20 * MS, 'pending', now=2.0)             # pending when the jump comes
    assert s.add(A, 0, 'restart', now=2.01) == []           # back to stamp 0 (> 1 s back)
    c = s.counters
    assert c.time_jumps == 1 and c.dropped_on_jump == 1 and c.late == 0 and s.pending == 1
    out = s.add(B, 0, 'b', now=2.01) + s.add(C, 0, 'c', now=2.01)
    assert stamps(out) == [0] and out[0].time_jump == (99 * 20 * MS, 0) and out[0].complete
    out = [x for t in (A, B, C) for x in s.add(t, 20 * MS, t, now=2.03)]
    assert stamps(out) == [20 * MS] and out[0].time_jump is None      # the new timeline goes on


def test_a_small_step_back_is_late_not_a_jump():
    s = make(jump_threshold=1.0, max_pending=5)
    for k in range(100):
        feed(s, k, (A, B, C))
    assert s.add(A, 60 * 20 * MS, 'x', now=2.0) == []        # 0.78 s back: within the threshold,
    # and older than the 5 remembered samples: late
    assert s.counters.time_jumps == 0 and s.counters.late == 1


def test_duplicates_and_jumps_never_grow_memory():
    s = make(max_pending=5, jump_threshold=0.5)
    for rep in range(20):                                    # a bag looping 20 times, every message twice
        for k in range(50):
            for t in (A, B, C):
                s.add(t, k * 20 * MS, t, now=rep + k * 0.001)
                s.add(t, k * 20 * MS, t, now=rep + k * 0.001)
            assert s.pending <= 5 and len(s._recent) <= 5
    c = s.counters
    assert c.time_jumps == 19 and c.duplicates == 20 * 50 * 3 and c.released == 20 * 50


def test_pending_samples_are_bounded():
    s = make(max_pending=5, timeout=100.0, topic_timeout=200.0)
    out = []
    for k in range(20):                     # only A arrives: nothing completes, nothing times out
        out += s.add(A, k * 20 * MS, k, now=0.0)
        assert s.pending <= 5
    assert stamps(out) == [k * 20 * MS for k in range(15)]
    assert all(x.reason == 'overflow' for x in out) and s.counters.overflows == 15


def test_stamps_within_the_tolerance_form_one_sample():
    s = make(tolerance_ns=2 * MS)
    s.add(A, 100 * MS, 'a', now=0.0)
    s.add(B, 101 * MS, 'b', now=0.0)
    out = s.add(C, 99 * MS, 'c', now=0.0)
    assert stamps(out) == [100 * MS] and out[0].complete


def test_flush_and_reset():
    s = make()
    s.add(A, 0, 'a', now=0.0)
    s.add(B, 20 * MS, 'b', now=0.0)
    assert stamps(s.flush()) == [0, 20 * MS]
    s.reset()
    out = [x for t in (A, B, C) for x in s.add(t, 0, t, now=1.0)]   # an old stamp is accepted again
    assert stamps(out) == [0]


def test_rejects_bad_settings_and_unknown_topics():
    with pytest.raises(ValueError):
        StampSynchronizer(())
    with pytest.raises(ValueError):
        make(timeout=0.0)
    with pytest.raises(ValueError, match='topic_timeout > timeout'):
        make(timeout=0.5, topic_timeout=0.5)
    with pytest.raises(ValueError, match='jump_threshold > 0'):
        make(jump_threshold=0.0)
    with pytest.raises(KeyError, match='/a, /b, /c'):
        make().add('/x', 0, None, now=0.0)


def test_sample_inputs_reads_the_contract_channels():
    from types import SimpleNamespace as NS
    msgs = {
        I.TOPIC_ACCEL_FRONT: {'linear_acceleration': {'x': 1.0, 'y': 2.0}},
        I.TOPIC_STEER: NS(angle=0.05),
        I.TOPIC_WHEEL_SPEEDS: {'front_left': 18.0, 'front_right': math.nan},
    }
    names = ('ax_front', 'ay_front', 'ax_rear')
    y, steer, w = sample_inputs(msgs, [I.SENSOR_CHANNELS[n] for n in names], I.STEER_CHANNEL,
                                I.WHEEL_CHANNELS['front_left'], I.WHEEL_CHANNELS['front_right'])
    np.testing.assert_array_equal(y, [1.0, 2.0, np.nan])     # the rear IMU message is missing
    assert steer == 0.05 and w == 18.0                          # NaN front-right wheel ignored


def test_input_hold():
    hold = InputHold(timeout_ns=100 * MS)
    assert hold('steer', 0, 0.1) == 0.1
    assert hold('steer', 60 * MS, math.nan) == 0.1
    assert math.isnan(hold('steer', 200 * MS, math.nan))
    assert math.isnan(hold('w', 0, math.nan))
    assert hold.held == 1 and hold.missing == 2
    hold.reset()                                             # forgets the values, keeps the counts
    assert math.isnan(hold('steer', 210 * MS, math.nan)) and hold.held == 1 and hold.missing == 3
