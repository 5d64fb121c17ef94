# GitHub Actions: gate the controller on every push and pull request.
# Copy to .github/workflows/avo-gate.yml. The job fails (exit 1) when a requirement fails and
# on a bad spec (exit 2); the verdict, JUnit XML, JSON and the counterexamples are kept.
name: avo-verify gate

on:
  push:
  pull_request:

jobs:
  gate:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip

      - name: Install the toolkit (and a controller package of your own, if any)
        run: |
          python -m pip install --upgrade pip
          python -m pip install -e .
          # python -m pip install -e examples/gate/my_controller

      # GITHUB_STEP_SUMMARY is set by Actions: the gate appends its verdict table there.
      # The first run in a fresh checkout compiles the numba kernels (a few seconds).
      - name: Gate
        run: |
          avo-verify gate examples/gate/avo.toml \
            --junit gate-results/junit.xml \
            --json gate-results/gate.json \
            --counterexamples gate-results/counterexamples

      - name: Upload counterexamples and reports
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: avo-gate-results
          path: gate-results/
          if-no-files-found: ignore

      # Optional: show the JUnit testcases in the checks tab (any JUnit reporter works).
      - name: Test report
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: gate-results/junit.xml
          check_name: avo-verify gate
