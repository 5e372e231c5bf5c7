# rosdep keys of pmech_ros that resolve to pip packages: Ubuntu noble's (the Jazzy platform's)
# python3-matplotlib is 3.6, python3-ezdxf older than 1.3 and python3-distributed of 2024,
# below what requirements.txt needs (docs/cell.md, Install on a native Jazzy). Use it with
#   echo "yaml file://$PWD/resource/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-pmech.list
#   rosdep update && rosdep install --from-paths . -y
python3-matplotlib-pmech-pip:
  ubuntu:
    pip:
      packages: [matplotlib>=3.7]
  debian:
    pip:
      packages: [matplotlib>=3.7]
python3-ezdxf-pmech-pip:
  ubuntu:
    pip:
      packages: [ezdxf>=1.3]
  debian:
    pip:
      packages: [ezdxf>=1.3]
python3-dask-distributed-pmech-pip:
  ubuntu:
    pip:
      packages: ["dask[distributed]==2026.11.0"]
  debian:
    pip:
      packages: ["dask[distributed]==2026.11.0"]
python3-canopen-pmech-pip:
  ubuntu:
    pip:
      packages: [canopen==2.4.1]
  debian:
    pip:
      packages: [canopen==2.4.1]
