import sys


def pytest_terminal_summary(terminalreporter):
    # The largest relative difference of any number from the command's
    # (test_analyze.MAX_REL), for the CI log.
    mod = sys.modules.get("test_analyze")
    if mod is not None:
        terminalreporter.write_line(
            f"guvsort.analyze vs the command: largest relative difference {mod.MAX_REL[0]:.3g}"
        )
