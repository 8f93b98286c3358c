# The README's test command on every push and pull request, so a fork gets the same check as the project's CI.
name: test
on: [push, pull_request]
jobs:
  test:
    runs-on: ubuntu-latest
    timeout-minutes: 90
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      # The CC0 object set lives beside the clone (../shared/data/objects): fetched and verified from its public
      # sources with the package's own tool (assimp-py converts the .fbx files).
      - name: the object set
        run: |
          python -m venv .venv
          .venv/bin/pip install -q -c constraints.txt torch
          .venv/bin/pip install -q -c constraints.txt -e ".[notebooks,test]" assimp-py
          .venv/bin/python -m atlasnet_lib.data.fetch --dest ../shared/data/objects
      - name: Chromium for the browser test
        run: sudo apt-get update -qq && sudo apt-get install -y -qq chromium || echo "no chromium, the browser test skips"
      - name: the test command
        run: bash run.sh test
