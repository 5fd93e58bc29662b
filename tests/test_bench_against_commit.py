from collections import defaultdict

from tests._scripts import load_script


def test_lines_are_matched_by_words_and_occurrence_and_ratios_are_this_over_the_other():
    bench = load_script("bench/against_commit.py")
    other, here, lines = defaultdict(list), defaultdict(list), {}
    # two rows that differ only by a number (the size) stay apart: keyed by their occurrence too
    for side, rounds in ((other, [[(64, 2.0), (128, 8.0)], [(64, 4.0), (128, 8.0)]]), (here, [[(64, 1.5), (128, 12.0)]] * 2)):
        for rows in rounds:
            for k, (size, ms) in enumerate(rows):
                line = f"small {size} {ms} ms"
                key = f"{bench.skeleton(line)} [{k}]"
                side[key].append(bench.numbers(line))
                lines[key] = line
    lines["only # here [0]"], here["only # here [0]"] = "only 3 here", [[3.0]]
    report = bench.compare(other, here, lines)
    assert report[0] == "small 64 1.5 ms   | x1.00 x0.50" and report[1] == "small 128 12 ms   | x1.00 x1.50"
    assert report[2] == "  (here only) only 3 here"


def test_log_records_on_stdout_are_not_figures():
    bench = load_script("bench/against_commit.py")
    assert bench.LOG_LINE.match("2026-12-18 18:13:48,172 [torchrl][INFO] storage") and not bench.LOG_LINE.match("   64   0.53")
