# GitHub Actions: gate a pull request against the controller of its base branch.
# Copy to .github/workflows/avo-regression-gate.yml. The job fails (exit 1) when the changed
# controller is worse than the base branch's by more than the margins of the spec, and on a
# bad spec (exit 2). Verdict, JUnit XML, JSON and the counterexamples (candidate-only
# failures, each replayed with the baseline too) are kept as an artifact.
#
# How the baseline is found: the base branch is checked out into `base/`, and its controller
# module is copied under another module name (Python cannot import two modules of the same
# name), then named as `module:attr` with --baseline. The example gates the user controller
# of examples/gate/my_controller (a single module, `policy.py`, that imports only
# avo_verify); a controller package that imports itself by its own name needs its
# imports renamed too, or a base-branch copy installed under another distribution name.
name: avo-verify regression gate

on:
  pull_request:

jobs:
  regression-gate:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - name: Check out the pull request
        uses: actions/checkout@v4

      - name: Check out the base branch into base/
        uses: actions/checkout@v4
        with:
          ref: ${{ github.event.pull_request.base.sha }}
          path: base

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip

      - name: Install the toolkit and the pull request's controller
        run: |
          python -m pip install --upgrade pip
          python -m pip install -e .
          python -m pip install -e examples/gate/my_controller

      - name: The base branch's controller as module base_policy
        run: |
          mkdir -p baseline
          cp base/examples/gate/my_controller/my_controller/policy.py baseline/base_policy.py

      # Episode i of both controllers sees the same scenario draw and the same sensor noise.
      # GITHUB_STEP_SUMMARY is set by Actions: the gate appends its verdict table there.
      - name: Gate (the pull request's controller against the base branch's)
        env:
          PYTHONPATH: ${{ github.workspace }}/baseline
        run: |
          avo-verify gate examples/gate/regression.toml \
            --controller my_controller.policy:Policy \
            --baseline base_policy:Policy \
            --junit gate-results/junit.xml \
            --json gate-results/gate.json \
            --counterexamples gate-results/counterexamples

      - name: Upload counterexamples and reports
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: avo-regression-gate
          path: gate-results/
          if-no-files-found: ignore

      - name: Test report
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: gate-results/junit.xml
          check_name: avo-verify regression gate
