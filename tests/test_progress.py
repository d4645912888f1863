"""kac_tools.runs.progress: the one status line of the tools, fed by episodes or by work items."""
import io

from kac_tools.runs.progress import Progress


def test_rate_counts_from_the_first_update():
    bar = Progress("t", 5000, stream=io.StringIO())
    assert bar.rate(0, now=100.0) == 0.0
    assert bar.rate(1000, now=101.0) == 1000.0
    assert bar.rate(3000, now=102.0) == 1500.0     # (3000 - 0) / (102 - 100)


def test_update_writes_a_line_per_tenth_off_a_terminal():
    out = io.StringIO()
    bar = Progress("run", 100, stream=out)
    for done in range(0, 101, 5):
        bar.update(0, 1, done, done)
    lines = out.getvalue().splitlines()
    assert len(lines) == 11                         # deciles 0..10
    assert lines[0].startswith("[run] episode 1/1 step 0 | 0/100 steps")
    assert "ETA ?" in lines[0]


def test_advance_writes_forced_and_final_lines_off_a_terminal():
    out = io.StringIO()
    bar = Progress("crawler", 4, stream=out)
    bar.advance(0, "trials")                        # within every_s of the start: no line
    bar.advance(2, "trials; last X", force=True)
    bar.advance(3, "trials")                        # within every_s again: none
    bar.advance(4, "trials")                        # the end: a line
    bar.finish()                                    # not a terminal: nothing more
    lines = out.getvalue().splitlines()
    assert [line.split(" |")[0] for line in lines] == [
        "[crawler] 2/4 trials; last X", "[crawler] 4/4 trials"]
    assert all(" min, ETA " in line for line in lines)
