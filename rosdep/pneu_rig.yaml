# pneu-rig's own rosdep keys: the Python libraries the packages need that have no rosdep key
# resolving on Ubuntu 24.04 noble in rosdistro's rosdep/python.yaml (checked against the saved
# excerpt docker/upstream_keys.yaml, whose `absent:` and `rosdep_keys:` say why each is here).
# The names follow rosdistro's convention for pip keys: python3-<PyPI name>-pip.
#
# Register this file with rosdep (once per machine, as root), then update:
#   echo "yaml file://$PWD/rosdep/pneu_rig.yaml" \
#     | sudo tee /etc/ros/rosdep/sources.list.d/50-pneu-rig.list
#   rosdep update
# after which `rosdep install --from-paths src --ignore-src -y` resolves every key of the four
# package.xml files. rosdep runs pip for the keys below; on noble pip refuses the system
# interpreter (PEP 668), so install them into a virtual environment instead (the container does:
# docker/requirements.txt pins them at requirements.lock's versions).
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-mcap-ros2-support-pip:
  debian:
    pip:
      packages: [mcap-ros2-support]
  ubuntu:
    pip:
      packages: [mcap-ros2-support]
# rosdistro's python3-numba resolves on Debian and on Ubuntu bionic and focal only.
python3-numba-pip:
  debian:
    pip:
      packages: [numba]
  ubuntu:
    pip:
      packages: [numba]
python3-pydoe3-pip:
  debian:
    pip:
      packages: [pyDOE3]
  ubuntu:
    pip:
      packages: [pyDOE3]
# scikit-fuzzy 0.5's wheel does not declare networkx and packaging, which it imports.
python3-scikit-fuzzy-pip:
  debian:
    pip:
      packages: [scikit-fuzzy, networkx, packaging]
  ubuntu:
    pip:
      packages: [scikit-fuzzy, networkx, packaging]
python3-statsmodels-pip:
  debian:
    pip:
      packages: [statsmodels]
  ubuntu:
    pip:
      packages: [statsmodels]
# The sweeps (pneu_offline.sweep): Dask's distributed scheduler and dask itself (its config:
# the sweep's own cluster starts with some defaults turned down), SALib's Saltelli sample and
# Sobol indices, and pyarrow, the Parquet writer of the dataset.
python3-dask-pip:
  debian:
    pip:
      packages: [dask]
  ubuntu:
    pip:
      packages: [dask]
python3-distributed-pip:
  debian:
    pip:
      packages: [distributed]
  ubuntu:
    pip:
      packages: [distributed]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
python3-salib-pip:
  debian:
    pip:
      packages: [SALib]
  ubuntu:
    pip:
      packages: [SALib]
