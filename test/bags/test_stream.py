"""The streamed timeline gives exactly what the batch timeline gives, however the log is split
into batches; it releases steps while reading (bounded memory); the replay's outputs do not
depend on the batch and block sizes; the columnar output messages are estimate_messages'."""
from __future__ import annotations

import filecmp

import numpy as np
import pytest

from vehicle_estimator.bags.stream import StreamTimeline
from vehicle_estimator.bags.timeline import TopicTimes, build

T = 0.02
MS = 1_000_000
CHANNELS = {   # name -> (topic, field column, rule)
    'sensor.a': ('imu', 0, 'window'), 'sensor.b': ('imu', 1, 'window'),
    'steer': ('steer', 0, 'hold'),
    'w.front_left': ('wheels', 0, 'hold'), 'w.front_right': ('wheels', 1, 'hold'),
    'w.fallback': ('odom', 0, 'hold'),
    'truth.u': ('truth', 0, 'window'),
    'truth.v': ('silent', 0, 'window'),
}


def messy_log(seed, loops=2, early_end=True, seconds=None):
    """Messages (file order) of a log with everything the rules handle: a 100 Hz step topic
    (jitter), 20 Hz steering with a silence beyond the input timeout, wheels with a dropout (odometry
    fallback), duplicates, late messages, latency per topic, a loop (backward jump) that one
    topic does not make, a topic that ends early and one that is empty."""
    rng = np.random.default_rng(seed)
    rates = {'imu': 10, 'steer': 50, 'wheels': 20, 'odom': 20, 'truth': 20}
    msgs = []                     # (log time, topic, stamp, values)
    dur = int(rng.integers(3000, 6000)) * MS if seconds is None else int(seconds * 1000) * MS
    for lp in range(loops):
        base = lp * (dur + 40 * MS) if lp else 0
        offset = int(rng.integers(0, 500)) * MS if lp else 0     # the loop starts the stamps again
        for topic, period in rates.items():
            if topic == 'truth' and lp == loops - 1 and loops > 1:
                continue                                               # truth does not loop
            t = int(rng.integers(0, period)) * MS
            end = dur * (0.6 if (early_end and topic == 'odom' and lp == 0) else 1.0)
            while t < end:
                stamp = t + (int(rng.integers(-300, 300)) * 1000 if topic == 'imu' else 0)
                skip = (topic == 'steer' and 1000 * MS <= t < 1700 * MS) or (topic == 'wheels' and 2000 * MS <= t < 2300 * MS)
                if not skip:
                    vals = rng.standard_normal(2)
                    if rng.random() < 0.02:
                        vals[rng.integers(2)] = np.nan
                    lat = int(rng.integers(0, 3)) * MS + (int(rng.integers(20, 200)) * MS if rng.random() < 0.01 else 0)
                    msgs.append((base + t + lat, topic, offset + stamp, vals))
                    if rng.random() < 0.01:
                        msgs.append((base + t + lat, topic, offset + stamp, vals))                  # duplicate
                    if rng.random() < 0.01 and t > 100 * MS:
                        msgs.append((base + t + lat + 1, topic, offset + stamp - 30 * MS, vals))    # late
                t += period * MS + (int(rng.integers(-2, 3)) * 100_000 if topic != 'imu' else 0)
    msgs.sort(key=lambda m: m[0])
    return msgs


def batch_reference(msgs, topics):
    tt, vals = {}, {}
    for topic in topics:
        sel = [m for m in msgs if m[1] == topic]
        tt[topic] = TopicTimes(np.array([m[2] for m in sel], np.int64), np.arange(len(sel)))
        vals[topic] = np.array([m[3] for m in sel]).reshape(len(sel), 2)
    chans = {n: (topic, vals[topic][:, col], rule) for n, (topic, col, rule) in CHANNELS.items()}
    return build(tt, chans, 'imu', T, 0.5, 1.0)


def streamed(msgs, topics, cuts, expected):
    tl = StreamTimeline({n: (topic, rule) for n, (topic, _c, rule) in CHANNELS.items()}, topics, 'imu', T, 0.5, 1.0,
                        expected)
    blocks, pending = [], []
    bounds = [0, *sorted(cuts), len(msgs)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        part = msgs[a:b]
        for topic in topics:
            sel = [m for m in part if m[1] == topic]
            if not sel:
                continue
            v = np.array([m[3] for m in sel]).reshape(len(sel), 2)
            tl.feed(topic, np.array([m[2] for m in sel], np.int64),
                    {n: v[:, col] for n, (tp, col, _r) in CHANNELS.items() if tp == topic}, len(sel))
        blocks += tl.advance()
        pending.append(tl.pending_messages)
    blocks += tl.finish()
    return tl, blocks, pending


def assert_same(tl, blocks, ref):
    assert [s.index for s in tl.segments] == [s.index for s in ref.segments]
    for seg, rs in zip(tl.segments, ref.segments):
        mine = [b for b in blocks if b.segment == seg.index]
        st = np.concatenate([b.stamps for b in mine]) if mine else np.zeros(0, np.int64)
        np.testing.assert_array_equal(st, rs.stamps)
        for name, v in rs.values.items():
            got = np.concatenate([b.values[name] for b in mine]) if mine else np.zeros(0)
            np.testing.assert_array_equal(got, v, err_msg=f'segment {seg.index} {name}')
        assert (seg.steps, seg.skipped, seg.decimated) == (len(rs.stamps), rs.skipped, rs.decimated)
    assert {k: vars(v) for k, v in tl.order_stats.items()} == {k: vars(v) for k, v in ref.order_stats.items()}
    assert tl.warnings == ref.warnings


@pytest.mark.parametrize('seed', range(6))
def test_streamed_timeline_equals_the_batch_timeline(seed):
    msgs = messy_log(seed)
    topics = ['imu', 'steer', 'wheels', 'odom', 'truth', 'silent']
    ref = batch_reference(msgs, topics)
    assert len(ref.segments) == 2 and ref.order_stats['imu'].jumps == 1
    assert ref.order_stats['imu'].duplicates and sum(s.out_of_order for s in ref.order_stats.values())
    assert sum(s.skipped for s in ref.segments) > 0
    counts = {t: sum(1 for m in msgs if m[1] == t) for t in topics}
    rng = np.random.default_rng(100 + seed)
    for n_cuts, expected in ((0, None), (1, counts), (7, None), (60, counts), (len(msgs) - 1, counts)):
        cuts = rng.choice(np.arange(1, len(msgs)), size=n_cuts, replace=False).tolist()
        tl, blocks, _ = streamed(msgs, topics, cuts, expected)
        assert_same(tl, blocks, ref)


@pytest.mark.parametrize('interpolate', [True, False])
def test_inputs_are_interpolated_between_their_samples_or_held(interpolate):
    """time.inputs: a 20 Hz steering ramp read at 50 Hz steps lies on the ramp (held: half a
    period late on average); after a gap beyond the input timeout, and before a NaN sample, it is
    held. The streamed timeline gives the same numbers."""
    step = np.arange(0, 3000, 20) * MS
    st = np.arange(0, 3000, 50) * MS
    st = st[(st < 1000 * MS) | (st >= 1700 * MS)]              # a 0.7 s silence: beyond the 0.5 s timeout
    ramp = st / 1e9 * 0.1
    ramp[st == 2500 * MS] = np.nan
    topics = {'imu': TopicTimes(step, np.arange(len(step))), 'steer': TopicTimes(st, np.arange(len(st))),
              'wheels': TopicTimes(step, np.arange(len(step)))}
    chans = {'sensor.a': ('imu', np.zeros(len(step)), 'window'), 'steer': ('steer', ramp, 'hold'),
             'w.direct': ('wheels', np.full(len(step), 30.0), 'hold')}
    ref = build(topics, chans, 'imu', T, 0.5, 1.0, interpolate=interpolate)
    seg = ref.segments[0]
    t, got = seg.stamps, seg.values['input.steer']
    held = np.interp(t, st, np.arange(len(st))).astype(int)     # index of the newest sample at or before
    on_line = (t < 950 * MS) | ((t >= 1700 * MS) & (t < 2450 * MS)) | (t >= 2550 * MS) & (t < 2950 * MS)
    if interpolate:
        np.testing.assert_allclose(got[on_line], t[on_line] / 1e9 * 0.1, rtol=1e-12, atol=1e-15)
    else:
        np.testing.assert_array_equal(got[on_line], ramp[held[on_line]])
        assert np.mean(t[on_line] / 1e9 * 0.1 - got[on_line]) > 0.9 * 0.1 * 0.02    # 20 ms late on average
    bridge = (t > 1000 * MS) & (t <= 1500 * MS)                   # held over the silence, then stale
    np.testing.assert_array_equal(got[bridge], ramp[st == 950 * MS][0])
    assert not np.any((t > 1500 * MS) & (t < 1700 * MS))         # skipped: no fresh steer
    before_nan = (t > 2450 * MS) & (t < 2500 * MS)
    np.testing.assert_array_equal(got[before_nan], ramp[st == 2450 * MS][0])
    tl = StreamTimeline({n: (tp, r) for n, (tp, _v, r) in chans.items()}, topics, 'imu', T, 0.5, 1.0,
                        interpolate=interpolate)
    blocks = []
    for a in range(0, len(step), 7):                             # in batches
        for name, (tp, v, _r) in chans.items():
            tt = topics[tp].stamps
            sel = (tt >= step[a]) & (tt < (step[a + 7] if a + 7 < len(step) else np.inf))
            tl.feed(tp, tt[sel], {name: v[sel]}, int(sel.sum()))
        blocks += tl.advance()
    blocks += tl.finish()
    np.testing.assert_array_equal(np.concatenate([b.values['input.steer'] for b in blocks]), got)


def test_streaming_releases_steps_while_reading():
    """With the bag's counts known, what is held back stays small however long the log is
    (the silent topic is complete from the start, the topic that ends early once its count is
    read); without them the silent topic holds everything back until the end of the file."""
    msgs = messy_log(3, loops=1, seconds=20)
    topics = ['imu', 'steer', 'wheels', 'odom', 'truth', 'silent']
    counts = {t: sum(1 for m in msgs if m[1] == t) for t in topics}
    cuts = list(range(100, len(msgs), 100))
    tl, blocks, pending = streamed(msgs, topics, cuts, counts)
    assert len(blocks) > len(cuts) * 0.8
    assert max(pending) < 300 < len(msgs) / 10        # the 0.7 s steering silence holds about 140 samples
    tl2, blocks2, pending2 = streamed(msgs, topics, cuts, None)
    assert max(pending2) > len(msgs) / 2 and len(blocks2) == 1
    assert_same(tl, blocks, batch_reference(msgs, topics))


# -- the replay, streamed -----------------------------------------------------------------------
@pytest.fixture(scope='module')
def messy_bag(tmp_path_factory):
    """A 12 s simulator bag in 8 KiB chunks (about 60), looped once with a steering silence, a
    truth topic that stops early and duplicated messages: several segments, skipped steps."""
    import vehicle_source_sim as vss
    from vehicle_estimator import bags

    from .test_errors import _restamp, _rewrite
    d = tmp_path_factory.mktemp('messy')
    sim = vss.simulate('cog_identification', seed=101, duration=12.0, perturb={'h': 0.2})
    base = bags.write_sim_bag(sim, d / 'base')

    def edit(msgs):
        last = max(m[2] for m in msgs)
        out = []
        for i, (topic, typ, t, data) in enumerate(msgs):
            if topic == '/vehicle/steer' and 3e9 <= t < 4e9:
                continue
            if topic == '/vehicle/ground_truth' and t > 10e9:
                continue
            out.append((topic, typ, t, data))
            if topic == '/vehicle/accel/front' and i % 97 == 0:
                out.append((topic, typ, t, data))
            if topic == '/vehicle/accel/rear' and i % 89 == 0 and t > 1e8:
                out.append((topic, typ, t, _restamp(data, t - 50_000_000)))
        return out + [(topic, typ, t + last + 20_000_000, data) for topic, typ, t, data in msgs
                      if topic != '/vehicle/true_parameters']
    return _rewrite(base, d / 'messy', edit, chunk_size=8192)


def test_replay_outputs_do_not_depend_on_batch_and_block_sizes(messy_bag, config, noise_file, tmp_path):
    """Streamed in batches of one chunk and filter blocks of 7 steps, or all at once: the same
    bytes in estimates/ and estimates.csv."""
    from vehicle_estimator import bags
    small = bags.replay(messy_bag, config, tmp_path / 'small', noise=noise_file, plots=False, batch_messages=1,
                        block_steps=7)
    huge = bags.replay(messy_bag, config, tmp_path / 'huge', noise=noise_file, plots=False,
                       batch_messages=10 ** 9, block_steps=10 ** 9)
    st = small.summary['steps']
    assert st['segments'] == 2 and st['skipped_no_input'] > 0 and small.steps > 1000
    from vehicle_estimator.bags.mcapio import McapReader
    assert len(McapReader(bags.open_bag(messy_bag).files[0]).chunk_channels) > 50      # many chunks
    for rel in ('estimates/estimates.mcap', 'estimates/metadata.yaml', 'estimates.csv'):
        assert filecmp.cmp(small.out / rel, huge.out / rel, shallow=False), rel
    for k in ('u', 'h', 'nis', 'true_u', 'stamp_ns', 'segment'):
        np.testing.assert_array_equal(small.table[k], huge.table[k], err_msg=k)
    assert small.summary['topics'] == huge.summary['topics']
    assert small.summary['steps'] == huge.summary['steps']


def test_streamed_replay_equals_the_batch_timeline(messy_bag, config, noise_file, tmp_path):
    """The replay's steps and inputs are those of timeline.build over the whole bag at once
    (extract.load_channels, what identification uses), run through Estimator.run_block."""
    from vehicle_estimator import bags
    from vehicle_estimator.bags import mapping as mp
    from vehicle_estimator.bags.extract import load_channels
    from vehicle_estimator.estimator import Estimator
    from vehicle_estimator.filters import NoiseMatrices
    res = bags.replay(messy_bag, config, tmp_path / 'o', noise=noise_file, plots=False, batch_messages=50)
    bag = bags.open_bag(messy_bag)
    bm = mp.default(set(bag.topics), config.sensors.names).for_sensors(
        config.sensors.names, {s.name: s.kind for s in config.sensors.sensors})
    ch = load_channels(bag, bm, config.adapted_names, optional=('truth.', 'param.'))
    tl = ch.timeline(bm.step_on, config.filter.T, config.input_timeout, bm.time_jump)
    noise = NoiseMatrices.load(noise_file)
    u, nis, stamps = [], [], []
    for seg in tl.segments:
        Y = np.column_stack([seg.values[f'sensor.{s}'] for s in config.sensors.names])
        blk = Estimator(config, noise).run_block(Y, seg.values['input.steer'], seg.values['input.w'])
        u.append(blk.states['u'])
        nis.append(blk.nis)
        stamps.append(seg.stamps)
    np.testing.assert_array_equal(res.table['u'], np.concatenate(u))
    np.testing.assert_array_equal(res.table['nis'], np.concatenate(nis))
    np.testing.assert_array_equal(res.table['stamp_ns'], np.concatenate(stamps))
    assert res.summary['steps']['skipped_no_input'] == sum(s.skipped for s in tl.segments)
    assert res.summary['steps']['decimated'] == sum(s.decimated for s in tl.segments)
    for t, st in tl.order_stats.items():
        assert res.summary['topics'][t]['duplicates'] == st.duplicates
        assert res.summary['topics'][t]['out_of_order'] == st.out_of_order
        assert res.summary['topics'][t]['backward_jumps'] == st.jumps


def test_message_columns_equal_estimate_messages(test_sim, config, noise_file):
    """interface.estimate_message_columns + BatchEncoder.encode_columns give, row for row, the
    bytes of estimate_messages + BatchEncoder.encode (incl. an absurd innovation: NIS inf)."""
    from vehicle_estimator import interface as itf
    from vehicle_estimator.bags.cdr import BatchEncoder
    from vehicle_estimator.bags.typestores import writer_typestore
    from vehicle_estimator.estimator import Estimator
    from vehicle_estimator.filters import NoiseMatrices

    from .helpers import sim_inputs
    Y, steer, w = sim_inputs(test_sim, config)
    Y = Y[:40].copy()
    Y[5, 1] = 1e300            # absurd: innovation / std overflows to inf
    Y[6, 0] = np.nan           # a missing channel
    blk = Estimator(config, NoiseMatrices.load(noise_file)).run_block(Y, steer[:40], w[:40])
    stamps = 1_700_000_000_000_000_000 + np.arange(40, dtype=np.int64) * 20_000_001
    bounds = {'h': (0.1, 1.2), 'b': (0.5, 2.0)}
    cols = itf.estimate_message_columns(blk, stamps, bounds, 3.5)
    store = writer_typestore()
    per_step = [itf.estimate_messages(blk.estimate(k), int(stamps[k]), bounds, 3.5) for k in range(40)]
    assert per_step[5][itf.TOPIC_INNOVATIONS]['sensors'][1]['nis'] == np.inf
    for topic in (itf.TOPIC_STATE, itf.TOPIC_PARAMETERS, itf.TOPIC_TYRE_LOADS, itf.TOPIC_INNOVATIONS):
        typ = itf.MESSAGE_TYPES[topic]
        rows = BatchEncoder.for_columns(store, typ, cols[topic]).encode_columns(cols[topic], 40)
        ref, own = BatchEncoder(store, typ, per_step[0][topic]).encode([m[topic] for m in per_step])
        assert not own
        np.testing.assert_array_equal(rows, ref, err_msg=topic)
        assert bytes(store.serialize_cdr(store.deserialize_cdr(rows[7].tobytes(), typ), typ)) == rows[7].tobytes()


def test_empty_truth_columns_are_dropped_at_the_end(config, noise_file, tmp_path):
    """A truth topic that is recorded but empty and a true parameter never given (b, with only h
    perturbed) give no true_ columns: the CSV equals that of the bag without the truth topic."""
    import vehicle_source_sim as vss
    from vehicle_estimator import bags
    from vehicle_estimator.bags.bagfile import OutputBag
    sim = vss.simulate('cog_identification', seed=101, duration=3.0, perturb={'h': 0.2})
    src = bags.open_bag(bags.write_sim_bag(sim, tmp_path / 'src'))
    msgs = sorted(((tm.topic, int(t), d, int(o)) for tm in src.read().topics.values()
                   for t, d, o in zip(tm.log_times, tm.datas, tm.order)), key=lambda m: m[3])
    types = {t: i.type for t, i in src.topics.items()}
    for name, keep_topic in (('empty', True), ('none', False)):
        with OutputBag(tmp_path / name, {t: ty for t, ty in types.items()
                                         if keep_topic or t != '/vehicle/ground_truth'}, chunk_size=4096) as out:
            for topic, t, d, _ in msgs:
                if topic != '/vehicle/ground_truth':
                    out.write(topic, t, d)
    assert bags.open_bag(tmp_path / 'empty').topics['/vehicle/ground_truth'].count == 0
    a = bags.replay(tmp_path / 'empty', config, tmp_path / 'a', noise=noise_file, plots=False, batch_messages=1)
    b = bags.replay(tmp_path / 'none', config, tmp_path / 'b', noise=noise_file, plots=False)
    header = (a.out / 'estimates.csv').read_text().splitlines()[0].split(',')
    assert 'true_h' in header and 'true_b' not in header and 'true_u' not in header
    assert filecmp.cmp(a.out / 'estimates.csv', b.out / 'estimates.csv', shallow=False)
    assert set(a.table) == set(header) and set(a.summary['rms_vs_truth']) == {'h'}


# -- the live node's timeline -------------------------------------------------------------------
def live(msgs, topics, wait, poll_every=0.01):
    """``LiveTimeline`` fed message by message at the log's receive times, polled as a node's timer."""
    from vehicle_estimator.bags.stream import LiveTimeline

    tl = LiveTimeline({n: (topic, rule) for n, (topic, _c, rule) in CHANNELS.items()}, topics, 'imu', T, 0.5, 1.0,
                      wait=wait)
    blocks, next_poll = [], None
    for t_ns, topic, stamp, vals in msgs:
        now = t_ns / 1e9
        while next_poll is not None and next_poll < now:
            blocks += tl.poll(next_poll)
            next_poll += poll_every
        next_poll = now if next_poll is None else next_poll
        blocks += tl.add(topic, stamp, {n: vals[col] for n, (tp, col, _r) in CHANNELS.items() if tp == topic}, now)
    blocks += tl.finish()
    return tl, blocks


def concat(blocks, name=None):
    if not blocks:
        return np.zeros(0)
    return np.concatenate([b.stamps if name is None else b.values[name] for b in blocks])


@pytest.mark.parametrize('seed', range(3))
def test_live_timeline_waiting_long_enough_gives_the_replay_numbers(seed):
    """Fed as the messages arrive (latency up to 0.2 s, a silent topic, one that ends early, a
    loop one topic does not make), waiting longer than any topic's lag: the steps and every
    value the replay's, nothing late."""
    msgs = messy_log(seed)
    topics = ['imu', 'steer', 'wheels', 'odom', 'truth', 'silent']
    ref = batch_reference(msgs, topics)
    tl, blocks = live(msgs, topics, wait=0.5)
    for seg in ref.segments:
        mine = [b for b in blocks if b.segment == seg.index]
        np.testing.assert_array_equal(concat(mine), seg.stamps)
        for name, v in seg.values.items():
            np.testing.assert_array_equal(concat(mine, name), v, err_msg=f'segment {seg.index} {name}')
    assert tl.live.late == 0 and tl.live.waits > 0            # the silent topic is waited out
    assert tl.live.waited_for['silent'] >= len(concat(blocks)) - len(ref.segments[0].stamps) // 2
    st = tl.stats()
    assert (st.steps, st.skipped, st.decimated) == (sum(len(s.stamps) for s in ref.segments),
                                                     sum(s.skipped for s in ref.segments),
                                                     sum(s.decimated for s in ref.segments))
    assert {k: vars(v) for k, v in tl.order_stats.items() if k != 'silent'} == \
        {k: vars(v) for k, v in ref.order_stats.items() if k != 'silent'}


def multirate(steer_latency=0.001, n=300):
    """An IMU at 100 Hz (the step topic), steering at 20 Hz (stamps +3 ms) and a wheel speed at
    50 Hz (+7 ms), as (receive time, topic, stamp, values) in arrival order."""
    msgs = []
    for k in range(n):
        t = k * 10 * MS
        msgs.append((t, 'imu', t, {'sensor.a': float(k)}))
        if k % 5 == 0:
            msgs.append((t + 3 * MS + int(steer_latency * 1e9), 'steer', t + 3 * MS, {'steer': 0.001 * k}))
        if k % 2 == 0:
            msgs.append((t + 9 * MS, 'w', t + 7 * MS, {'w.direct': 15.0 + 0.01 * k}))
    return sorted(msgs, key=lambda m: m[0])


def feed_live(msgs, wait):
    from vehicle_estimator.bags.stream import LiveTimeline

    tl = LiveTimeline({'sensor.a': ('imu', 'window'), 'steer': ('steer', 'hold'), 'w.direct': ('w', 'hold')},
                      ['imu', 'steer', 'w'], 'imu', T, 0.5, 1.0, wait=wait)
    out, released = [], {}
    for t_ns, topic, stamp, vals in msgs:
        now = t_ns / 1e9
        for blk in tl.poll(now) + tl.add(topic, stamp, vals, now):
            out.append(blk)
            released.update({int(s): now for s in blk.stamps})
    return tl, out + tl.finish(), released


def test_live_timeline_steps_on_a_multirate_stream_at_the_filter_rate():
    """A 100 Hz step topic drives a 50 Hz filter: every second message a step, spacing T; each
    step released as soon as the slowest input has a message at or after it."""
    tl, out, released = feed_live(multirate(), wait=0.1)
    stamps = concat(out)
    assert abs(tl.step_period() - T) < 1e-12
    assert np.all(np.diff(stamps) == 20 * MS) and len(stamps) + tl.stats().skipped == 150
    assert tl.stats().skipped == 1                          # at 0, before the first steering
    assert tl.live.waits == 0 and tl.live.late == 0
    lag = np.array([released[s] - s / 1e9 for s in stamps if s in released])     # not those of finish()
    assert lag.max() <= 0.05 + 0.003 + 0.001 + 1e-9        # steering's period, its offset and latency


def test_live_timeline_waits_at_most_wait_and_counts_what_comes_late():
    """Steering 0.12 s behind, a wait of 0.05 s: steps go without it (its held value), its
    messages then come late and are counted; no step waits longer than wait (+ the time to the
    next poll: here the next message, at most 10 ms and the 3 ms offset later)."""
    tl, out, released = feed_live(multirate(steer_latency=0.12), wait=0.05)
    stamps = concat(out)
    assert len(stamps) + tl.stats().skipped == 150 and tl.stats().skipped == 4    # before the first steering
    assert tl.live.steps_waited_out > 100
    assert tl.live.late > 40 and tl.live.waited_for['steer'] == tl.live.steps_waited_out
    # (not the last 0.1 s: no IMU message comes after them to poll the timeline)
    lag = np.array([released[s] - s / 1e9 for s in stamps if s in released and s < 2.9e9])
    assert lag.max() <= 0.05 + 0.013 + 1e-9
    ref_tl, ref_out, _ = feed_live(multirate(steer_latency=0.12), wait=10.0)   # waits for everything
    assert ref_tl.live.late == 0
    mine = dict(zip(concat(out).tolist(), zip(concat(out, 'sensor.a'), concat(out, 'input.steer'))))
    ref = dict(zip(concat(ref_out).tolist(), zip(concat(ref_out, 'sensor.a'), concat(ref_out, 'input.steer'))))
    assert set(mine) <= set(ref) and len(ref) - len(mine) == 3     # three more before the first steering
    assert all(mine[k][0] == ref[k][0] for k in mine)               # the IMU's windows: the same
    assert sum(mine[k][1] != ref[k][1] for k in mine) > 100          # steering: an older value held


def test_live_timeline_restart_takes_the_stream_from_the_start_again():
    """After ``restart`` (the node's ~/reset) the same stream from its first stamp makes the same
    steps as the first time, not a time jump; the counts go on."""
    msgs = multirate(n=100)
    tl, first, _ = feed_live(msgs, wait=0.1)
    n_messages = tl.live.messages
    tl.restart()
    again = []
    for t_ns, topic, stamp, vals in msgs:
        again += tl.add(topic, stamp, vals, 10.0 + t_ns / 1e9)
    again += tl.finish()
    assert [b.segment for b in again] == [0] * len(again)
    np.testing.assert_array_equal(concat(again), concat(first))
    np.testing.assert_array_equal(concat(again, 'input.steer'), concat(first, 'input.steer'))
    assert tl.live.messages == 2 * n_messages and tl.order_stats['imu'].jumps == 0
