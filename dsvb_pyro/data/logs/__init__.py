"""Robot logs (ROS 1/2 bags, MCAP, HDF5, MATLAB) to the tidy table: readers, the source mapping, one clock."""

from .sources import Sources, parse_spec, sources_from_toml  # noqa: F401
from .tabulate import Converted, convert_logs, write_converted  # noqa: F401
