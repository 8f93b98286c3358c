# conda env create -f environment.yml && conda activate atlasnet && pip install -c constraints.txt -e ".[notebooks,test]"
# Same dependencies as pyproject.toml (with its notebooks and test extras; tests/test_packaging.py checks it), the
# exact versions from constraints.txt (torch 2.13.0, the CPU build that run.sh installs). On a CUDA machine, drop
# torch and the constraints line below for the pytorch/pytorch-cuda packages of your CUDA version; the code is
# device-agnostic.
name: atlasnet
channels:
  - conda-forge
dependencies:
  - python=3.11
  - pip
  - numpy>=1.26
  - scipy>=1.11
  - trimesh>=4.0
  - rtree>=1.0
  - matplotlib>=3.8
  - pillow>=10
  - tqdm>=4.66
  - jupyterlab>=4
  - ipywidgets>=8
  - pytest>=8
  - pip:
      - -c constraints.txt
      - torch
      - embreex>=2.17
      - pymeshlab>=2023.12
      - libigl>=2.5
      - xatlas>=0.0.9
      - anny>=0.6
      - nbmake>=1.5
      - nbstripout>=0.7
      - k3d>=3.2
      - playwright>=1.50
      - ruff
      - import-linter
      - pre-commit>=3
