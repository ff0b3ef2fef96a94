"""`monitor.plotstyle`: one convention for what a line or a marker means, in every picture."""

from monitor import plotstyle as style


def test_a_limit_s_colour_is_its_level_and_its_line_its_direction():
    assert style.limit_style("alert", "rise")["color"] == style.COLOURS["alert"]
    assert style.limit_style("danger", "fall")["color"] == style.COLOURS["danger"]
    assert style.limit_style("alert", "rise")["ls"] == "-"
    assert style.limit_style("alert", "fall")["ls"] == "--"


def test_an_alarm_says_what_raised_it_or_that_it_came_back_down():
    window = style.alarm_label("alert", "normal", "rise", "window")
    cusum = style.alarm_label("alert", "normal", "rise", "cusum")
    assert window == "alert (a window past the rise limit)"
    assert cusum == "alert (CUSUM: a sustained rise)"
    assert style.alarm_style("alert", "normal", "rise", "cusum")["marker"] == "D"
    assert style.alarm_style("danger", "alert", "fall", "window")["marker"] == "v"
    assert style.alarm_label("alert", "danger", "rise", "window") == "back down to alert"
    assert style.alarm_label("normal", "alert", "rise", "cusum") == "back to normal"
    assert not style.raised("alert", "danger") and style.raised("danger", "alert")
