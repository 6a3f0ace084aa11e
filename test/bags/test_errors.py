"""Bag trouble is reported clearly: missing topics, unknown field paths, truncated and corrupt
files (replayed up to the damage, outputs kept), timestamps going backwards (documented rules),
bad mapping files, identification without what it needs; CLI exit codes."""
from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest

import vehicle_source_sim as vss
from vehicle_estimator import bags
from vehicle_estimator.bags import mcapio
from vehicle_estimator.bags.mapping import default, from_dict
from vehicle_estimator.model import param_index

from .helpers import MAPPING_EXAMPLE, SAMPLE_BAGS, config_dict


def mcap_of(bag):
    return next(bags.open_bag(bag).files.__iter__())


def mapping_dict(**over):
    d = {'sensors': {n: {'topic': '/vehicle/accel/front' if 'front' in n else '/vehicle/accel/rear',
                         'field': f'linear_acceleration.{n[1]}'} for n in ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')},
         'inputs': {'steer': {'topic': '/vehicle/steer', 'field': 'angle'},
                    'w': {'front_left': {'topic': '/vehicle/wheel_speeds', 'field': 'front_left'},
                          'front_right': {'topic': '/vehicle/wheel_speeds', 'field': 'front_right'}}}}
    d.update(over)
    return d


# -- topics and fields ------------------------------------------------------------------------
def test_missing_topic_names_what_the_bag_contains(test_bag, config, noise_file, tmp_path):
    d = mapping_dict()
    d['sensors']['ay_rear']['topic'] = '/imu/nope'
    with pytest.raises(bags.TopicNotFoundError) as exc:
        bags.replay(test_bag, config, tmp_path / 'o', mapping=from_dict(d), noise=noise_file, plots=False)
    msg = str(exc.value)
    assert '/imu/nope' in msg and '/vehicle/accel/front' in msg and 'sensor_msgs/msg/Imu' in msg


def test_unknown_field_path_names_the_fields_that_exist(test_bag, config, noise_file, tmp_path):
    d = mapping_dict()
    d['sensors']['ay_front']['field'] = 'linear_acceleration.w'
    with pytest.raises(bags.FieldPathError) as exc:
        bags.replay(test_bag, config, tmp_path / 'o', mapping=from_dict(d), noise=noise_file, plots=False)
    msg = str(exc.value)
    assert 'ay_front' in msg and "'w'" in msg and 'x (float64), y (float64), z (float64)' in msg


@pytest.mark.parametrize('path,words', [
    ('header', ['std_msgs/msg/Header', 'stamp, frame_id']),
    ('header.frame_id', ['string', 'not a number']),
    ('orientation_covariance', ['array', 'index']),
    ('orientation_covariance.9', ['out of range']),
    ('orientation_covariance[x]', ['selects by name']),
    ('linear_acceleration[x]', ['no field', 'x (float64)']),
    ('linear..x', ['malformed']),
])
def test_field_path_errors(path, words):
    from vehicle_estimator.bags.cdr import resolve
    from vehicle_estimator.bags.typestores import writer_typestore
    with pytest.raises(bags.FieldPathError) as exc:
        resolve(writer_typestore(), 'sensor_msgs/msg/Imu', path)
    for w in words:
        assert w in str(exc.value)


def test_not_a_bag(tmp_path):
    with pytest.raises(bags.BagNotFoundError, match='does not exist'):
        bags.open_bag(tmp_path / 'nothing')
    f = tmp_path / 'x.mcap'
    f.write_bytes(b'hello, not a bag at all')
    with pytest.raises(bags.BagFormatError, match='not an MCAP file'):
        bags.open_bag(f)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(bags.BagNotFoundError, match='no metadata.yaml'):
        bags.open_bag(tmp_path / 'empty')


# -- truncated and corrupt files --------------------------------------------------------------
@pytest.fixture(scope='module')
def full_replay(tmp_path_factory, noise_file):
    """The committed CoG test bag (15 chunks of 64 KiB) replayed in full, for the damaged copies."""
    out = tmp_path_factory.mktemp('full') / 'out'
    return bags.replay(SAMPLE_BAGS / 'cog_identification_seed101', config_dict(), out, noise=noise_file, plots=False)


def _cfg():
    from vehicle_estimator import config as C
    return C.from_dict(config_dict(), 'test')


@pytest.mark.parametrize('fraction', [0.35, 0.8, 0.999])
def test_truncated_bag_is_replayed_up_to_the_cut(full_replay, noise_file, tmp_path, fraction):
    data = mcap_of(SAMPLE_BAGS / 'cog_identification_seed101').read_bytes()
    f = tmp_path / 'cut.mcap'
    f.write_bytes(data[:int(len(data) * fraction)])
    res = bags.replay(f, _cfg(), tmp_path / 'out', noise=noise_file, plots=False)
    n = res.steps
    assert 0 < n <= full_replay.steps
    if fraction < 0.99:
        assert isinstance(res.read_error, bags.BagTruncatedError)
        err = res.read_error
        assert err.messages > 0 and err.offset == len(data[:int(len(data) * fraction)])
        assert 'cut off' in str(err) and 'messages' in str(err) and n < full_replay.steps
        assert res.summary['read']['error']
    else:     # the data section is complete, only the index is cut: everything is read
        assert res.read_error is None and n == full_replay.steps
        assert any('no summary' in w for w in res.summary['warnings'])
    # what was read is replayed exactly as in the full replay, and the outputs are valid bags
    for k in ('u', 'v', 'h', 'b', 'nis'):
        np.testing.assert_array_equal(res.table[k], full_replay.table[k][:n])
    from rosbags.rosbag2 import Reader
    with Reader(res.paths['bag']) as r:
        assert r.message_count == 4 * n
    assert (res.out / 'estimates.csv').read_text().count('\n') == n + 1


def test_corrupt_chunk_is_reported_with_how_far_it_was_read(full_replay, noise_file, tmp_path):
    data = bytearray(mcap_of(SAMPLE_BAGS / 'cog_identification_seed101').read_bytes())
    mid = len(data) // 2
    data[mid:mid + 40] = bytes(40)
    f = tmp_path / 'bad.mcap'
    f.write_bytes(bytes(data))
    res = bags.replay(f, _cfg(), tmp_path / 'out', noise=noise_file, plots=False)
    err = res.read_error
    assert isinstance(err, bags.BagCorruptError)
    assert 0 < err.offset < mid and err.messages > 0 and err.last_time_ns is not None
    assert f'read up to byte {err.offset} of {len(data)}' in str(err)
    n = res.steps
    assert 0 < n < full_replay.steps
    np.testing.assert_array_equal(res.table['u'], full_replay.table['u'][:n])


def test_garbage_after_the_header_is_a_corrupt_record(tmp_path):
    data = mcap_of(SAMPLE_BAGS / 'cog_identification_seed101').read_bytes()
    f = tmp_path / 'g.mcap'
    f.write_bytes(data[:60] + bytes(range(256)) * 4)
    r = mcapio.McapReader(f)
    res = r.scan()
    assert isinstance(res.error, bags.BagReadError) and res.messages == 0


def test_cli_exit_status_3_for_a_damaged_bag(tmp_path, noise_file, capsys):
    from vehicle_estimator.cli import main
    data = mcap_of(SAMPLE_BAGS / 'cog_identification_seed101').read_bytes()
    f = tmp_path / 'cut.mcap'
    f.write_bytes(data[:len(data) // 2])
    rc = main(['replay', str(f), '--config', 'config/estimator.yaml', '--noise', str(noise_file), '--out',
               str(tmp_path / 'o'), '--no-plots', '--quiet'])
    err = capsys.readouterr().err
    assert rc == 3 and 'cut off' in err and 'outputs' in err
    assert (tmp_path / 'o' / 'estimates' / 'metadata.yaml').is_file()


def test_cli_exit_status_2_with_the_message(test_bag, tmp_path, capsys):
    from vehicle_estimator.cli import main
    m = tmp_path / 'm.yaml'
    m.write_text('sensors: {ax_front: {topic: /x, field: y}}\ninputs: {steer: {topic: /s, field: a}, '
                 'w: {topic: /w, field: b}}\nbogus: 1\n')
    rc = main(['replay', str(test_bag), '--config', 'config/estimator.yaml', '--mapping', str(m), '--out',
               str(tmp_path / 'o')])
    err = capsys.readouterr().err
    assert rc == 2 and 'unknown key(s) bogus' in err and 'valid keys' in err


# -- timestamps going backwards ----------------------------------------------------------------
def _rewrite(src, dst, edit, chunk_size=1 << 20, keep_topics=False):
    """Copy a bag message by message through ``edit(list of (topic, type, t, raw))``; with
    ``keep_topics`` every topic of ``src`` is declared in ``dst``, with messages or not."""
    from vehicle_estimator.bags.bagfile import OutputBag
    bag = bags.open_bag(src)
    res = bag.read()
    msgs = []
    for tm in res.topics.values():
        msgs += [(tm.topic, tm.type, int(t), d, int(o)) for t, d, o in zip(tm.log_times, tm.datas, tm.order)]
    msgs.sort(key=lambda m: m[4])
    declared = {m[0]: m[1] for m in msgs}
    msgs = edit([m[:4] for m in msgs])
    types = declared if keep_topics else {m[0]: m[1] for m in msgs}
    with OutputBag(dst, types, chunk_size=chunk_size) as out:
        for topic, _, t, d in msgs:
            out.write(topic, t, d)
    return dst


def _restamp(raw, stamp):
    """The same CDR message with another header stamp (bytes 4..12)."""
    import struct
    return raw[:4] + struct.pack('<iI', stamp // 1_000_000_000, stamp % 1_000_000_000) + raw[12:]


def test_duplicates_and_out_of_order_messages_are_dropped_and_counted(test_bag, config, noise_file, replayed,
                                                                      tmp_path):
    def edit(msgs):
        out = []
        for i, (topic, typ, t, d) in enumerate(msgs):
            out.append((topic, typ, t, d))
            if topic == '/vehicle/accel/front' and i % 97 == 0:
                out.append((topic, typ, t, d))                              # duplicate
            if topic == '/vehicle/accel/rear' and i % 89 == 0 and t > 100_000_000:
                out.append((topic, typ, t, _restamp(d, t - 50_000_000)))    # 50 ms late
        return out
    bag = _rewrite(test_bag, tmp_path / 'dup', edit)
    res = bags.replay(bag, config, tmp_path / 'out', noise=noise_file, plots=False)
    topics = res.summary['topics']
    assert topics['/vehicle/accel/front']['duplicates'] > 0
    assert topics['/vehicle/accel/rear']['out_of_order'] > 0
    assert res.summary['steps']['segments'] == 1
    for k in ('u', 'h', 'nis'):
        np.testing.assert_array_equal(res.table[k], replayed.table[k])


def test_looped_bag_restarts_the_filter_per_segment(test_bag, config, noise_file, replayed, tmp_path):
    """The recording twice in a row (stamps start again): two segments, the second replayed
    from a fresh filter and therefore identical to the first."""
    def edit(msgs):
        last = max(m[2] for m in msgs)
        return msgs + [(topic, typ, t + last + 20_000_000, d) for topic, typ, t, d in msgs]
    bag = _rewrite(test_bag, tmp_path / 'loop', edit)
    res = bags.replay(bag, config, tmp_path / 'out', noise=noise_file, plots=False)
    n = replayed.steps
    assert res.summary['steps']['segments'] == 2 and res.steps == 2 * n
    assert res.summary['topics']['/vehicle/accel/front']['backward_jumps'] == 1
    seg = res.table['segment']
    for k in ('u', 'v', 'h', 'b', 'stamp_ns'):
        np.testing.assert_array_equal(res.table[k][seg == 0], replayed.table[k])
        np.testing.assert_array_equal(res.table[k][seg == 1], replayed.table[k])


def test_inputs_missing_skip_steps(test_bag, config, noise_file, replayed, tmp_path):
    """Steering silent for 1 s: held for input_timeout (0.5 s), then steps are skipped."""
    def edit(msgs):
        return [m for m in msgs if not (m[0] == '/vehicle/steer' and 1.0e9 <= m[2] < 2.0e9)]
    bag = _rewrite(test_bag, tmp_path / 'gap', edit)
    res = bags.replay(bag, config, tmp_path / 'out', noise=noise_file, plots=False)
    skipped = res.summary['steps']['skipped_no_input']
    assert skipped == 25          # (1.5 s, 2.0 s): older than 0.5 s; the step at 2.0 s has steering again
    assert res.steps == replayed.steps - skipped


# -- mapping files -----------------------------------------------------------------------------
@pytest.mark.parametrize('edit,words', [
    (lambda d: d.update(bogus=1), ['unknown key(s) bogus', 'valid keys']),
    (lambda d: d['sensors']['ax_front'].update(scale='x'), ['sensors.ax_front.scale', 'number']),
    (lambda d: d['sensors']['ax_front'].update(convention='NED'), ['unknown sign convention', 'SAE']),
    (lambda d: d['sensors']['ax_front'].pop('field'), ['missing key', 'field']),
    (lambda d: d['inputs'].pop('w'), ["missing 'w'"]),
    (lambda d: d['inputs']['w'].update(fallback={'from': 'gps', 'topic': '/g', 'field': 'v'}), ['vehicle_speed']),
    (lambda d: d['inputs']['w'].update(rear_left={'topic': '/w', 'field': 'rl'}),
     ["one axle's wheels", 'rear_left/rear_right', 'not wheels of both']),
    (lambda d: d['inputs'].update(w_free={'rear_left': {'topic': '/w', 'field': 'rl'},
                                          'front_right': {'topic': '/w', 'field': 'fr'}}),
     ['inputs.w_free', "the free axle's wheels"]),
    (lambda d: d['inputs'].update(w_free={'front_left': {'topic': '/w', 'field': 'fl'}}),
     ['inputs.w_free', "the front wheels are w's"]),
    (lambda d: d['inputs'].update(w_free={'fallback': {'topic': '/w', 'field': 'v'}}),
     ['inputs.w_free', 'unknown key(s) fallback']),
    (lambda d: d.update(time={'source': 'wall'}), ['time.source', 'header, log']),
    (lambda d: d.update(time={'inputs': 'spline'}), ['time.inputs', 'interpolate, hold']),
    (lambda d: d.update(time={'latency': {'/vehicle/steering': 0.03}}), ['time.latency', 'not a topic', '/vehicle/steer']),
    (lambda d: d.update(time={'latency': {'/vehicle/steer': 2.0}}), ['time.latency./vehicle/steer', '0-1 s']),
    (lambda d: d.update(time={'latency': 0.03}), ['time.latency', 'topic -> seconds']),
    (lambda d: d.update(truth={'yaw': {'topic': '/t', 'field': 'x'}}), ['truth.yaw', 'valid: u, v']),
    (lambda d: d.update(truth={'v': {'topic': '/t', 'field': 'x', 'position': {'x': 1.0}}}),
     ['truth.v.position', 'only truth.sideslip takes a position']),
    (lambda d: d.update(truth={'sideslip': {'topic': '/t', 'field': 'x', 'position': {'axle': 'roof'}}}),
     ['truth.sideslip.position', "unknown axle 'roof'", 'front, rear, cog']),
    (lambda d: d.update(truth={'sideslip': {'topic': '/t', 'field': 'x', 'position': {'x': 1.0, 'h': 0.2}}}),
     ['truth.sideslip.position', 'unknown key(s) h', 'axle, x, y, z']),
])
def test_mapping_errors_name_the_key_and_the_choices(edit, words):
    d = mapping_dict()
    edit(d)
    with pytest.raises(bags.MappingError) as exc:
        from_dict(d, 'm.yaml')
    for w in words:
        assert w in str(exc.value)


def test_mapping_must_cover_every_configured_sensor(config):
    d = mapping_dict()
    del d['sensors']['ay_rear']
    with pytest.raises(bags.MappingError, match='ay_rear'):
        from_dict(d).for_sensors(config.sensors.names, {s.name: s.kind for s in config.sensors.sensors})


def test_w_from_the_wheels_of_the_axle_the_configuration_drives(config):
    """The mapping's wheels are the driven ones: rear wheels for a front-driven configuration are
    refused with what to change; the rear-driven one takes them, and the suite's own topics give
    it the rear wheels."""
    from vehicle_estimator.bags.replay import configure
    d = mapping_dict()
    front = dict(d['inputs']['w'])
    d['inputs']['w'] = {'rear_left': {'topic': '/w', 'field': 'rl'}, 'rear_right': {'topic': '/w', 'field': 'rr'}}
    rear_wheels = from_dict(d, 'm.yaml')
    assert rear_wheels.w.axle == 'rear' and set(rear_wheels.w.sources()) == {'w.rear_left', 'w.rear_right'}
    with pytest.raises(bags.MappingError) as exc:
        configure(config, rear_wheels)
    assert all(s in str(exc.value) for s in ('m.yaml', 'rear wheels', 'model.driven_axle: rear'))
    assert 'where not set' not in str(exc.value)                   # config/estimator.yaml sets it
    with pytest.raises(bags.MappingError, match='front where not set'):
        configure(replace(config, raw={**config.raw, 'model': {}}), rear_wheels)
    rear_drive = replace(config, model=replace(config.model, driven_axle='rear'))
    assert configure(rear_drive, rear_wheels) is rear_drive
    # a rear drive without the rear brakes' share has fronts that never brake: warned about
    assert any('never brake' in c for c in rear_drive.caveats()) and not config.caveats()
    braked = replace(rear_drive, eta=rear_drive.eta.copy())
    braked.eta[param_index('brake_share_rear')] = 0.25
    assert not braked.caveats()
    assert not rear_wheels.w.caveats('m.yaml')
    d['inputs']['w'] = {k: v for k, v in front.items() if k != 'front_right'}
    assert 'front_left alone' in from_dict(d, 'm.yaml').w.caveats('m.yaml')[0]
    d['inputs']['w'] = dict(front)
    with pytest.raises(bags.MappingError, match='front wheels'):
        configure(rear_drive, from_dict(d, 'm.yaml'))
    own = default(set(), ('ax_front',), driven_axle='rear')
    assert {s.field for s in own.w.sources().values()} == {'rear_left', 'rear_right'}
    from vehicle_estimator.nodes.inputs import node_mapping          # the node without a mapping file
    node, _ = node_mapping('', {'/vehicle/wheel_speeds': '/car/wheels'}, (), 1.0, ('ax_front',),
                           {'ax_front': 'accel_x'}, 'rear')
    assert {(s.topic, s.field) for s in node.w.sources().values()} == {('/car/wheels', 'rear_left'),
                                                                        ('/car/wheels', 'rear_right')}
    assert node.w_free is None                                     # the free axle's only where asked for
    free, _ = node_mapping('', {'/vehicle/wheel_speeds': '/car/wheels'}, (), 1.0, ('ax_front',),
                           {'ax_front': 'accel_x'}, 'rear', free_wheels=True)
    assert {(s.topic, s.field) for s in free.w_free.sources().values()} == {('/car/wheels', 'front_left'),
                                                                             ('/car/wheels', 'front_right')}
    assert free.w.axle == 'rear' and default(set(), ('ax_front',), free_wheels=True).w_free.axle == 'rear'


def test_w_free_from_the_axle_the_configuration_does_not_drive(config):
    """inputs.w_free: the free axle's wheels, a channel of their own; the driven axle's refused."""
    from vehicle_estimator.bags.replay import configure
    d = mapping_dict()
    d['inputs']['w_free'] = {'rear_left': {'topic': '/w', 'field': 'rl'}, 'rear_right': {'topic': '/w', 'field': 'rr'}}
    bm = from_dict(d, 'm.yaml')
    assert bm.w_free.axle == 'rear' and {'w_free.rear_left', 'w_free.rear_right'} <= set(bm.channels())
    assert configure(config, bm) is config
    rear_drive = replace(config, model=replace(config.model, driven_axle='rear'))
    d['inputs']['w'], d['inputs']['w_free'] = d['inputs']['w_free'], {'rear_left': {'topic': '/w', 'field': 'rl'}}
    with pytest.raises(bags.MappingError, match="w's"):
        from_dict(d, 'm.yaml')
    d['inputs']['w'] = {'topic': '/w', 'field': 'w'}               # w itself: the axle is the configuration's
    with pytest.raises(bags.MappingError, match='w_free reads the rear wheels, which'):
        configure(rear_drive, from_dict(d, 'm.yaml'))


def test_mapping_file_errors(tmp_path):
    with pytest.raises(bags.MappingError, match='does not exist'):
        bags.load_mapping(tmp_path / 'none.yaml')
    f = tmp_path / 'bad.yaml'
    f.write_text('sensors: [unclosed')
    with pytest.raises(bags.MappingError, match='not valid YAML'):
        bags.load_mapping(f)
    assert bags.load_mapping(MAPPING_EXAMPLE).steer.convention == 'SAE'


# -- identification ----------------------------------------------------------------------------
def test_identify_parameters_need_their_true_values(tmp_path):
    sim = vss.simulate('noise_identification', seed=1, duration=2.0)
    bag = bags.write_sim_bag(sim, tmp_path / 'plain')
    with pytest.raises(bags.IdentifyError, match='perturb h=0.2'):
        bags.identify([bag], parameters=('h',))


def test_identify_parameter_not_carried(id_bag):
    with pytest.raises(bags.IdentifyError, match="parameter 'm'"):
        bags.identify([id_bag], parameters=('m',))


def test_identify_warns_on_missing_channels_and_short_runs(id_bag, tmp_path):
    def edit(msgs):
        return [m for m in msgs if m[0] != '/vehicle/gyro']
    bag = _rewrite(id_bag, tmp_path / 'nogyro', edit)
    res = bags.identify([bag])
    assert res.noise.sensor_names == ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')
    text = ' '.join(res.warnings)
    assert 'missing sensor channel(s) roll_rate, yaw_rate' in text and 's of data' in text


def test_identify_warns_on_non_stationary_channels(tmp_path):
    sim = vss.simulate('noise_identification', seed=3, duration=6.0)
    sim.sensors['ay_rear'] = sim.sensors['ay_rear'] + np.where(sim.t > 3.0, 2.0, 0.0)   # a bias step
    bag = bags.write_sim_bag(sim, tmp_path / 'drift')
    res = bags.identify([bag])
    assert any('ay_rear' in w and 'not stationary' in w for w in res.warnings)
    assert not any('ax_front' in w and 'not stationary' in w for w in res.warnings)


def test_identify_without_any_bag():
    with pytest.raises(bags.IdentifyError, match='no bags'):
        bags.identify([])


def test_out_folder_is_not_overwritten(test_bag, config, noise_file, tmp_path):
    out = tmp_path / 'o'
    out.mkdir()
    (out / 'x').write_text('keep')
    with pytest.raises(bags.BagError, match='not empty'):
        bags.replay(test_bag, config, out, noise=noise_file, plots=False)
    shutil.rmtree(out)


def _outputs(out):
    return {p.name: p.read_bytes() if p.is_file() else sorted(q.name for q in p.iterdir()) for p in out.iterdir()}


def test_force_replaces_the_old_outputs_only_after_success(test_bag, config, noise_file, tmp_path):
    out = tmp_path / 'o'
    bags.replay(test_bag, config, out, noise=noise_file, plots=False)
    (out / 'notes.txt').write_text('mine')              # not an output: --force leaves it alone
    before = _outputs(out)
    nosteer = _rewrite(test_bag, tmp_path / 'nosteer', lambda ms: [m for m in ms if m[0] != '/vehicle/steer'],
                       keep_topics=True)
    with pytest.raises(bags.BagDataError, match='no step had fresh inputs'):
        bags.replay(nosteer, config, out, noise=noise_file, plots=False, overwrite=True)
    assert _outputs(out) == before                     # the data error left the old outputs as they were
    res = bags.replay(test_bag, config, out, noise=noise_file, plots=False, overwrite=True, csv=False)
    assert sorted(p.name for p in out.iterdir()) == ['estimates', 'notes.txt', 'summary.yaml']
    assert res.paths['summary'] == out / 'summary.yaml' and res.paths['summary'].is_file()


def test_a_write_error_leaves_nothing_half_written(test_bag, config, noise_file, tmp_path, monkeypatch):
    import errno

    from vehicle_estimator.bags import bagfile
    out = tmp_path / 'o'
    bags.replay(test_bag, config, out, noise=noise_file, plots=False)
    before = _outputs(out)

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, 'No space left on device')
    monkeypatch.setattr(bagfile.OutputBag, 'write_rows', full)
    with pytest.raises(bags.BagError, match='No space left on device.*nothing written'):
        bags.replay(test_bag, config, out, noise=noise_file, plots=False, overwrite=True)
    assert _outputs(out) == before


@pytest.mark.parametrize('where', ['a file', 'below a file'])
def test_an_output_folder_that_cannot_be_made_is_one_line_status_2(test_bag, noise_file, tmp_path, capsys, where):
    from vehicle_estimator.cli import main
    f = tmp_path / 'f'
    f.write_text('')
    out = f if where == 'a file' else f / 'sub'
    rc = main(['replay', str(test_bag), '--config', 'config/estimator.yaml', '--noise', str(noise_file), '--out',
               str(out), '--no-plots'])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith('error:') and str(f) in err[0], err


def test_a_killed_run_leaves_only_a_staging_folder_that_the_next_run_clears(test_bag, config, noise_file, tmp_path):
    from vehicle_estimator.bags.replay import STAGE_PREFIX
    out = tmp_path / 'o'
    out.mkdir()
    (out / (STAGE_PREFIX + 'abc')).mkdir()              # what SIGKILL leaves behind
    (out / (STAGE_PREFIX + 'abc') / 'estimates.csv').write_text('partial')
    bags.replay(test_bag, config, out, noise=noise_file, plots=False)
    assert not list(out.glob(STAGE_PREFIX + '*')) and (out / 'summary.yaml').is_file()


@pytest.mark.parametrize('signame,how', [('SIGINT', 'raised'), ('SIGTERM', 'raised'), ('SIGINT', 'swallowed'),
                                         ('SIGINT', 'SystemError')])
def test_a_signal_ends_the_run_with_128_plus_its_number_and_nothing_written(
        test_bag, noise_file, tmp_path, capsys, monkeypatch, signame, how):
    """The signal arrives while the replay writes (the CSV); a library may swallow it (as
    matplotlib did) or turn it into a SystemError (as compiled code did)."""
    import os
    import signal
    import time

    import importlib

    from vehicle_estimator.cli import main
    rp = importlib.import_module('vehicle_estimator.bags.replay')
    sig = getattr(signal, signame)
    write = rp._Table.add

    def add(self, *a, **k):
        try:
            os.kill(os.getpid(), sig)
            time.sleep(0.01)                  # the handler runs here, in the main thread
        except KeyboardInterrupt:
            if how == 'raised':
                raise
            if how == 'SystemError':
                raise SystemError('<built-in function> returned a result with an exception set') from None
        return write(self, *a, **k)
    monkeypatch.setattr(rp._Table, 'add', add)
    out = tmp_path / 'o'
    # what the handlers were (a process started in the background by a shell has SIGINT ignored)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    rc = main(['replay', str(test_bag), '--config', 'config/estimator.yaml', '--noise', str(noise_file), '--out',
               str(out), '--no-plots', '--quiet'])
    assert rc == 128 + sig, capsys.readouterr()
    assert 'interrupted by ' + signame in capsys.readouterr().err
    assert not out.exists() or not list(out.iterdir())
    assert {s: signal.getsignal(s) for s in before} == before                # handlers restored


# -- fuzzing -----------------------------------------------------------------------------------
def _mutate(data: bytes, rng) -> bytes:
    d = bytearray(data)
    kind = rng.choice(['cut', 'flip', 'zeros', 'cut+flip', 'header', 'footer'])
    if kind.startswith('cut'):
        d = d[:rng.randrange(len(d))]
    if kind.endswith('flip'):
        for _ in range(rng.randint(1, 20)):
            if d:
                d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
    if kind == 'zeros' and d:
        a = rng.randrange(len(d))
        d[a:a + 300] = bytes(len(d[a:a + 300]))
    if kind == 'header':
        d[rng.randrange(8, 200)] ^= 0xFF
    if kind == 'footer':
        d[len(d) - rng.randrange(1, 400)] ^= 0xFF
    return bytes(d)


def test_fuzzed_files_fail_only_with_bag_errors(tmp_path):
    """Random cuts and bit flips: reading ends with the data it could read, or a BagError --
    never another exception, never a hang."""
    import random

    from vehicle_estimator.bags import cdr
    data = mcap_of(SAMPLE_BAGS / 'cog_identification_seed101').read_bytes()
    rng = random.Random(1)
    f = tmp_path / 'f.mcap'
    outcomes = set()
    for _ in range(80):
        f.write_bytes(_mutate(data, rng))
        try:
            bag = bags.open_bag(f)
            res = bag.read()
            for tm in res.topics.values():
                if tm.type in bag.typestore.fielddefs:
                    cdr.BatchDecoder(bag.typestore, tm.type, [], with_stamp=True).decode(tm.datas)
            outcomes.add('read' if res.error is None else type(res.error).__name__)
        except bags.BagError as exc:
            outcomes.add(type(exc).__name__)
    assert {'BagTruncatedError', 'BagCorruptError'} <= outcomes


def test_fuzzed_bags_replay_or_fail_cleanly(tmp_path, noise_file):
    import random
    data = mcap_of(SAMPLE_BAGS / 'cog_identification_seed101').read_bytes()
    rng = random.Random(7)
    for i in range(6):
        f = tmp_path / f'f{i}.mcap'
        f.write_bytes(_mutate(data, rng))
        try:
            res = bags.replay(f, _cfg(), tmp_path / f'o{i}', noise=noise_file, plots=False)
        except bags.BagError:
            continue
        assert (res.out / 'estimates' / 'metadata.yaml').is_file()


def test_fuzzed_mapping_files_fail_with_mapping_errors():
    import random
    rng = random.Random(3)
    junk = [None, 0, 1.5, 'x', [], ['a'], {}, {'topic': 3}, {'field': None}, True, {'from': 'x'}]
    base = mapping_dict()
    for _ in range(200):
        d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
        d['sensors'] = {k: dict(v) for k, v in base['sensors'].items()}
        where = rng.choice(['top', 'sensor', 'input', 'w', 'time'])
        if where == 'top':
            d[rng.choice(['sensors', 'inputs', 'time', 'truth', 'convention', 'version'])] = rng.choice(junk)
        elif where == 'sensor':
            d['sensors']['ax_front'][rng.choice(['topic', 'field', 'scale', 'offset', 'convention', 'position',
                                                 'stamp'])] = rng.choice(junk)
        elif where == 'input':
            d['inputs'] = dict(base['inputs'], steer=rng.choice(junk))
        elif where == 'w':
            d['inputs'] = dict(base['inputs'], w=rng.choice(junk))
        else:
            d['time'] = {rng.choice(['source', 'step_on', 'time_jump', 'inputs', 'latency', 'x']): rng.choice(junk)}
        try:
            from_dict(d)
        except bags.MappingError:
            pass


def test_compiled_record_walk_reads_what_the_record_loop_reads(tmp_path, monkeypatch):
    """Chunks walked by the compiled walker give the messages, numbers and errors of the
    record-by-record loop, on intact, cut and damaged files."""
    import random
    data = mcap_of(SAMPLE_BAGS / 'cog_identification_seed101').read_bytes()
    rng = random.Random(11)
    files = [data, data[:len(data) // 3]] + [_mutate(data, rng) for _ in range(40)]

    def scan(blob, compiled):
        monkeypatch.setattr(mcapio, '_WALK', None if compiled else False)
        f = tmp_path / 'x.mcap'
        f.write_bytes(blob)
        try:
            r = mcapio.McapReader(f)
        except bags.BagError as exc:
            return type(exc).__name__
        res = r.scan(wanted_topics={'/vehicle/accel/front', '/vehicle/steer', '/vehicle/ground_truth'})
        return (res.times, res.datas, res.order, res.messages, res.offset, type(res.error).__name__, str(res.error))
    errors = set()
    for blob in files:
        a, b = scan(blob, True), scan(blob, False)
        assert a == b
        errors.add(a[5] if isinstance(a, tuple) else a)
    assert {'NoneType', 'BagTruncatedError', 'BagCorruptError'} <= errors
    monkeypatch.setattr(mcapio, '_WALK', None)
    assert mcapio._walker() is not None          # numba is there: the first scan of each pair was compiled


@pytest.mark.parametrize('batch_messages', [1, 10**9])      # raised inside the walk, and at the final flush
def test_an_error_of_the_batch_consumer_is_not_reported_as_bag_damage(test_bag, batch_messages):
    class ConsumerBug(ValueError):
        pass

    def consumer(batch):
        raise ConsumerBug('the consumer failed, not the file')
    reader = mcapio.McapReader(mcap_of(test_bag))
    with pytest.raises(ConsumerBug):
        reader.scan(on_batch=consumer, batch_messages=batch_messages)
    assert reader.scan().error is None                        # the file itself reads cleanly


# -- degraded runs say so (issue 19) -----------------------------------------------------------
ACCELS = ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')


def _no_accelerations(test_sim, tmp_path):
    import copy
    sim = copy.copy(test_sim)
    sim.sensors = {k: (np.full_like(v, np.nan) if k in ACCELS else v) for k, v in test_sim.sensors.items()}
    return bags.write_sim_bag(sim, tmp_path / 'no_acc')


def _header_stamps(test_bag, tmp_path, stamp_of):
    """Every input message restamped: ``stamp_of(i, n, t)`` of its index among its topic's ``n``."""
    def edit(msgs):
        n = {}
        for m in msgs:
            n[m[0]] = n.get(m[0], 0) + 1
        seen, out = {}, []
        for topic, typ, t, d in msgs:
            i = seen[topic] = seen.get(topic, -1) + 1
            out.append((topic, typ, t, _restamp(d, stamp_of(i, n[topic], t)) if topic.startswith('/vehicle/') else d))
        return out
    return _rewrite(test_bag, tmp_path / 'stamps', edit)


DEGRADED = {
    'every accelerometer NaN': (lambda sim, bag, tmp: _no_accelerations(sim, tmp), [f'sensor {s}: no finite reading at any step' for s in ACCELS]),
    'a topic without messages': (
        lambda sim, bag, tmp: _rewrite(bag, tmp / 'empty', lambda ms: [m for m in ms if m[0] != '/vehicle/accel/rear'],
                                       keep_topics=True),
        ['/vehicle/accel/rear: no messages in the bag', 'sensor ax_rear: no finite reading']),
    'all stamps zero': (lambda sim, bag, tmp: _header_stamps(bag, tmp, lambda i, n, t: 0),
                        ['/vehicle/accel/front:', 'dropped for their stamps']),
    'stamps reversed': (lambda sim, bag, tmp: _header_stamps(bag, tmp, lambda i, n, t: (n - 1 - i) * 20_000_000),
                        ['/vehicle/steer:', 'dropped for their stamps']),
}


@pytest.mark.parametrize('case', list(DEGRADED))
def test_a_degraded_replay_says_so(case, test_sim, test_bag, config, noise_file, tmp_path):
    make, words = DEGRADED[case]
    bag = make(test_sim, test_bag, tmp_path)
    try:
        res = bags.replay(bag, config, tmp_path / 'out', noise=noise_file, plots=False)
    except bags.BagError as exc:        # nothing to replay at all is an error, with its reason
        pytest.fail(f'{case}: {exc}')
    text = ' | '.join(res.summary['warnings'])
    for w in words:
        assert w in text, (case, res.summary['warnings'])
    assert all(np.isfinite(res.table[k]).all() for k in ('u', 'v', 'h', 'b'))


def test_the_clean_replay_has_no_warnings(replayed):
    assert replayed.summary['warnings'] == []


def test_strict_replay_fails_a_degraded_run_with_status_4(test_sim, test_bag, noise_file, tmp_path, capsys):
    from vehicle_estimator.cli import main
    bag = _no_accelerations(test_sim, tmp_path)
    args = ['replay', str(bag), '--config', 'config/estimator.yaml', '--noise', str(noise_file), '--no-plots']
    assert main(args + ['--out', str(tmp_path / 'lenient')]) == 0
    capsys.readouterr()
    assert main(args + ['--out', str(tmp_path / 'strict'), '--strict']) == 4
    assert '--strict' in capsys.readouterr().err
    assert (tmp_path / 'strict' / 'summary.yaml').is_file()       # the outputs are kept to look into


def test_the_steer_lock_bag_says_diverged_then_recovers(tmp_path, noise_file):
    """The issue's bag: steer 10 rad for 6 s from 10 s, then +-10 rad alternating for 6 s."""
    import copy
    sim = vss.simulate('cog_identification', seed=101, duration=40.0)
    locked = copy.copy(sim)
    steer = sim.sensors['steer'].copy()
    a, b, clean = int(10 / sim.T), int(16 / sim.T), int(22 / sim.T)
    steer[a:b] = 10.0
    steer[b:clean] = 10.0 * np.where(np.arange(clean - b) % 2 == 0, 1.0, -1.0)
    locked.sensors = {**sim.sensors, 'steer': steer}
    bag = bags.write_sim_bag(locked, tmp_path / 'lock')
    res = bags.replay(bag, config_dict(), tmp_path / 'out', noise=noise_file, plots=False)
    c = res.summary['consistency']
    assert c['recoveries'] >= 1 and c['inputs_rejected']['steer'] == clean - a
    assert any('diverged' in w for w in res.summary['warnings'])
    t, u = res.table['t'], res.table['u']
    after = t >= clean * sim.T + 2.0
    assert np.abs(u[after] - sim.truth['u'][after]).max() < 1.0
