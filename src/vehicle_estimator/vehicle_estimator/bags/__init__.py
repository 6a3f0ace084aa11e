"""Bags (ROS 2 MCAP) without rosbag2: simulator runs to bags, noise identification from bags,
and offline replay of any vehicle's log through the EKF. ROS-free (rosbags and mcap only).

- :func:`write_sim_bag` -- a simulator run as a rosbag2/MCAP folder (``vehicle-estimator sim-to-bag``)
- :func:`identify` -- Q, R, S (or nominal matrices) from bags (``vehicle-estimator identify``)
- :func:`replay` -- a bag through the EKF, outputs as MCAP, CSV, PNG (``vehicle-estimator replay``)
- :func:`open_bag`, :func:`load_mapping` -- bag contents, mapping files
"""
from .bagfile import Bag, OutputBag, open_bag
from .errors import (BagCorruptError, BagDataError, BagError, BagFormatError, BagNotFoundError, BagReadError,
                     BagTruncatedError, FieldPathError, IdentifyError, MappingError, MessageDecodeError,
                     SchemaError, TopicNotFoundError)
from .identify import Identification
from .identify import run as identify
from .mapping import BagMapping
from .mapping import default as default_mapping
from .mapping import load as load_mapping
from .replay import ReplayResult, replay
from .simbag import read_description, write_sim_bag

__all__ = [
    'Bag', 'BagCorruptError', 'BagDataError', 'BagError', 'BagFormatError', 'BagMapping', 'BagNotFoundError',
    'BagReadError', 'BagTruncatedError', 'FieldPathError', 'Identification', 'IdentifyError', 'MappingError',
    'MessageDecodeError', 'OutputBag', 'ReplayResult', 'SchemaError', 'TopicNotFoundError', 'default_mapping',
    'identify', 'load_mapping', 'open_bag', 'read_description', 'replay', 'write_sim_bag',
]
