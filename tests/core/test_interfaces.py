"""The generated ``hdd_interfaces`` messages: fields, types, rclpy and rosbags round trips.

``make venv`` builds and installs the package into the venv (``scripts/build_interfaces.py``);
without it the module is skipped. The .msg texts are read from the installed
``share/hdd_interfaces/msg`` (what a rosbag2 writer stores as the schema), and compared with the
sources in ``ros2_ws/src/hdd_interfaces/msg``. Values are compared after decoding, never as
bytes (Fast-CDR leaves padding bytes uninitialised).
"""

from __future__ import annotations

import array
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from std_msgs.msg import Header

msgs = pytest.importorskip('hdd_interfaces.msg', reason='hdd_interfaces is not built: run '
                           'make venv (scripts/build_interfaces.py)')

SRC_MSG = REPO / 'ros2_ws' / 'src' / 'hdd_interfaces' / 'msg'

# The published interface: others code against these names and types.
FIELDS: dict[str, dict[str, str]] = {
    'Control': {'header': 'std_msgs/Header', 'u_v': 'float64'},
    'ControllerDescription': {
        'header': 'std_msgs/Header', 'run_id': 'string', 'kind': 'string', 'ts_s': 'float64',
        'kp_v_per_um': 'float64', 'kd_v_s_per_um': 'float64', 'ki_v_per_um_s': 'float64',
        'n_filter': 'float64', 'sos': 'float64[]', 'params_json': 'string'},
    'Measurement': {'header': 'std_msgs/Header', 'y_um': 'float64', 'd_um': 'float64'},
    'NnDescription': {
        'header': 'std_msgs/Header', 'run_id': 'string', 'name': 'string', 'ts_s': 'float64',
        'centers_y_um': 'float64[]', 'centers_dy_um': 'float64[]', 'widths_y_um': 'float64[]',
        'widths_dy_um': 'float64[]', 'gamma': 'float64[]', 'sigma': 'float64',
        'law': 'string', 'config_json': 'string'},
    'NnState': {'header': 'std_msgs/Header', 'f_hat_v': 'float64', 'weights_v': 'float64[]'},
    'PlantDescription': {
        'header': 'std_msgs/Header', 'run_id': 'string', 'plant_model': 'string',
        'ts_s': 'float64', 'n_samples': 'uint64', 'use_nn': 'bool',
        'wait_for_recorder': 'bool', 'scenario_json': 'string', 'plant_params_json': 'string'},
    'PlantTruth': {'header': 'std_msgs/Header', 'pivot_um': 'float64',
                   'pivot_velocity_um_s': 'float64', 'f_true_v': 'float64'},
    'RecorderAck': {'header': 'std_msgs/Header'},
    'RunEnd': {'header': 'std_msgs/Header', 'run_id': 'string', 'samples': 'uint64'},
}
NAMES = sorted(FIELDS)
# .msg type -> the rosidl type name that get_fields_and_field_types() reports
ROSIDL_TYPE = {'float64': 'double', 'float64[]': 'sequence<double>', 'string': 'string',
               'uint64': 'uint64', 'bool': 'boolean', 'std_msgs/Header': 'std_msgs/Header'}


def _parse_msg(text: str) -> dict[str, str]:
    """Field name -> type of a .msg text (this package uses no constants or defaults)."""
    fields = {}
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if line:
            typ, name = line.split()
            fields[name] = typ
    return fields


def _share_msg_dir() -> Path:
    """``share/hdd_interfaces/msg`` of the prefix the imported package was installed into."""
    prefix = Path(msgs.__file__).resolve().parents[5]  # lib/python3.X/site-packages/pkg/msg
    return prefix / 'share' / 'hdd_interfaces' / 'msg'


def _sample(name: str) -> dict[str, object]:
    """Distinct, exactly representable values for every field of message ``name``."""
    values: dict[str, object] = {}
    for i, (field, typ) in enumerate(FIELDS[name].items()):
        if typ == 'std_msgs/Header':
            values[field] = (1_700_000_000 + i, 123_456_789, f'hello/{name}')
        elif typ == 'float64':
            values[field] = -1.25e-3 * (i + 1) if i % 2 else 2.5 * (i + 1)
        elif typ == 'float64[]':
            values[field] = [0.5 * i, -3.0e-9, 1.0e6 + i, math.pi]
        elif typ == 'string':
            values[field] = f'{{"field": "{field}", "i": {i}, "unit": "\u00b5m"}}'
        elif typ == 'uint64':
            values[field] = 2**53 + 17 * i
        elif typ == 'bool':
            values[field] = bool(i % 2)
        else:
            raise AssertionError(f'no sample for {typ}')
    return values


def _to_rclpy(name: str, values: dict[str, object]):
    msg = getattr(msgs, name)()
    for field, value in values.items():
        if FIELDS[name][field] == 'std_msgs/Header':
            sec, nanosec, frame_id = value
            getattr(msg, field).stamp.sec = sec
            getattr(msg, field).stamp.nanosec = nanosec
            getattr(msg, field).frame_id = frame_id
        else:
            setattr(msg, field, value)
    return msg


def _values(name: str, msg) -> dict[str, object]:
    """Field values of an rclpy or a rosbags message, as plain Python values."""
    out: dict[str, object] = {}
    for field, typ in FIELDS[name].items():
        value = getattr(msg, field)
        if typ == 'std_msgs/Header':
            out[field] = (value.stamp.sec, value.stamp.nanosec, value.frame_id)
        elif typ == 'float64[]':
            assert isinstance(value, array.array | np.ndarray), type(value)
            assert (value.typecode == 'd' if isinstance(value, array.array)
                    else value.dtype == np.float64), value
            out[field] = [float(x) for x in value]
        else:
            out[field] = value
    return out


@pytest.fixture(scope='module')
def typestore():
    """A Jazzy typestore with the installed .msg texts of hdd_interfaces registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in NAMES:
        text = (_share_msg_dir() / f'{name}.msg').read_text()
        types.update(get_types_from_msg(text, f'hdd_interfaces/msg/{name}'))
    store.register(types)
    return store


def test_every_message_is_tested_and_built():
    assert sorted(p.stem for p in SRC_MSG.glob('*.msg')) == NAMES
    cmake = (SRC_MSG.parent / 'CMakeLists.txt').read_text()
    assert all(f'"msg/{n}.msg"' in cmake for n in NAMES)


@pytest.mark.parametrize('name', NAMES)
def test_msg_texts_match_the_interface(name):
    src = (SRC_MSG / f'{name}.msg').read_text()
    assert _parse_msg(src) == FIELDS[name]
    assert (_share_msg_dir() / f'{name}.msg').read_text() == src


@pytest.mark.parametrize('name', NAMES)
def test_fields_and_defaults(name):
    cls = getattr(msgs, name)
    assert cls.__module__.startswith('hdd_interfaces.msg.')
    assert cls.get_fields_and_field_types() == {
        f: ROSIDL_TYPE[t] for f, t in FIELDS[name].items()}
    msg = cls()
    for field, typ in FIELDS[name].items():
        value = getattr(msg, field)
        if typ == 'std_msgs/Header':
            assert isinstance(value, Header)
            assert (value.stamp.sec, value.stamp.nanosec, value.frame_id) == (0, 0, '')
        elif typ == 'float64':
            assert type(value) is float and value == 0.0, field
        elif typ == 'float64[]':
            assert isinstance(value, array.array) and value.typecode == 'd', field
            assert len(value) == 0, field
        elif typ == 'string':
            assert value == '', field
        elif typ == 'uint64':
            assert type(value) is int and value == 0, field
        elif typ == 'bool':
            assert value is False, field


def test_typed_defaults_of_the_examples():
    assert msgs.Measurement().y_um == 0.0
    weights = msgs.NnState().weights_v
    assert isinstance(weights, array.array) and weights.typecode == 'd'
    msg = msgs.NnState(weights_v=[1.0, 2.0])
    assert list(msg.weights_v) == [1.0, 2.0] and msg.weights_v.typecode == 'd'


@pytest.mark.parametrize('name', NAMES)
def test_rclpy_round_trip(name):
    values = _sample(name)
    msg = _to_rclpy(name, values)
    back = deserialize_message(serialize_message(msg), getattr(msgs, name))
    assert _values(name, back) == values
    assert back == msg


@pytest.mark.parametrize('name', NAMES)
def test_rosbags_reads_what_rclpy_wrote(name, typestore):
    values = _sample(name)
    raw = serialize_message(_to_rclpy(name, values))
    decoded = typestore.deserialize_cdr(raw, f'hdd_interfaces/msg/{name}')
    assert _values(name, decoded) == values


@pytest.mark.parametrize('name', NAMES)
def test_rclpy_reads_what_rosbags_wrote(name, typestore):
    values = _sample(name)
    typename = f'hdd_interfaces/msg/{name}'
    ours = typestore.deserialize_cdr(serialize_message(_to_rclpy(name, values)), typename)
    back = deserialize_message(bytes(typestore.serialize_cdr(ours, typename)),
                               getattr(msgs, name))
    assert _values(name, back) == values
