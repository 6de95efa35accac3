"""Progress lines: plain lines at quarters in a log, one redrawn line on a TTY, counts or seconds."""

import io

from slopemap.cli.progress import Progress


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_writes_plain_lines_when_not_a_tty():
    out = io.StringIO()
    p = Progress(out, redraw_s=0.0)
    p.start("[1/1] ridge", 8)
    for k in range(1, 9):
        p.update(k)
    p.finish("done")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert [line.split(": ")[1].split(",")[0] for line in lines[:-1]] == ["0/8 clouds", "2/8 clouds", "4/8 clouds",
                                                                        "6/8 clouds"]
    assert lines[-1].startswith("[1/1] ridge: 8/8 clouds in") and lines[-1].endswith("done")


def test_progress_redraws_one_line_on_a_tty():
    out = _Tty()
    p = Progress(out, width=10, redraw_s=0.0)
    p.start("[1/1] ridge", 4)
    p.update(2)
    p.finish("done")
    text = out.getvalue()
    assert "\r[1/1] ridge [#####.....] 2/4 clouds" in text
    assert text.count("\n") == 1 and text.endswith("done\n")


def test_a_float_total_prints_tenths_and_the_closing_note():
    out = _Tty()
    p = Progress(out, redraw_s=0.0)
    p.start("replay", 10.0, "s")
    p.update(5.0, "3 clouds")
    p.finish("6 clouds")
    text = out.getvalue()
    assert "5.0/10.0 s" in text and "3 clouds" in text
    assert text.endswith("replay: 10.0/10.0 s in 0.0 s; 6 clouds\n") and text.count("\n") == 1


def test_a_tty_is_redrawn_at_most_every_redraw_s():
    out = _Tty()
    p = Progress(out, redraw_s=3600.0)
    p.start("replay", 10.0, "s")
    p.update(5.0)
    assert out.getvalue().count("\r") == 1  # only the start's bar


def test_disabled_progress_writes_nothing():
    out = _Tty()
    p = Progress(out, enabled=False)
    p.start("replay", 10.0, "s")
    p.update(5.0)
    p.finish("done")
    assert out.getvalue() == ""


def test_a_note_gets_a_line_of_its_own_and_the_bar_is_drawn_again():
    stream = _Tty()
    p = Progress(stream, redraw_s=3600.0)  # no redraw but the forced one after the note
    p.start("[1/1] x", 10)
    p.note("watch it live")
    p.update(5)
    before, after = stream.getvalue().split("\r\033[Kwatch it live\n")
    assert "0/10" in before and "5/10" in after
