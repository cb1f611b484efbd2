"""The measurement table as a FreeCAD Spreadsheet: foot, last(s), allowance, target.

Side by side in the vocabulary of ISO 19409, as commercial last CAD shows it, so a last
engineer reads one table.  Columns are whatever the caller has: foot only, or foot,
standard last, custom last, allowance and target.
"""
import FreeCAD

# the order a last engineer reads them in: lengths, girths heel to toe, widths, heights
ORDER = ["foot_length", "stick_length", "last_bottom_length", "ball_girth", "waist_girth",
         "instep_girth", "long_heel_girth", "short_heel_girth", "ball_width", "ball_width_oblique",
         "heel_width", "instep_height", "toe_height", "toe_spring", "heel_height"]

LABELS = {
    "foot_length": "Foot length", "stick_length": "Stick length",
    "last_bottom_length": "Last-bottom length", "ball_girth": "Ball (joint) girth",
    "waist_girth": "Waist girth", "instep_girth": "Instep girth",
    "long_heel_girth": "Long heel girth", "short_heel_girth": "Short heel girth",
    "ball_width": "Ball width", "ball_width_oblique": "Ball width (oblique)",
    "heel_width": "Heel width", "instep_height": "Instep height", "toe_height": "Toe height",
    "toe_spring": "Toe spring", "heel_height": "Heel height",
}


def _numbers(d):
    return {k: float(v) for k, v in (d or {}).items() if isinstance(v, (int, float))}


def table_rows(columns):
    """[(label, [value or None per column])] for every measurement any column has."""
    cols = [_numbers(c) for _, c in columns]
    names = [n for n in ORDER if any(n in c for c in cols)]
    names += sorted({n for c in cols for n in c} - set(names))
    return [(LABELS.get(n, n.replace("_", " ").capitalize()), n, [c.get(n) for c in cols]) for n in names]


def make_measure_sheet(doc, columns, name="Measurements"):
    """columns: [(title, {measurement name: mm})]; returns the Spreadsheet::Sheet."""
    sheet = doc.addObject("Spreadsheet::Sheet", name)
    sheet.set("A1", "Measurement (mm)")
    letters = "BCDEFGH"
    for j, (title, _) in enumerate(columns):
        sheet.set(f"{letters[j]}1", str(title))
    for i, (label, key, values) in enumerate(table_rows(columns), start=2):
        sheet.set(f"A{i}", label)
        for j, value in enumerate(values):
            if value is not None:
                sheet.set(f"{letters[j]}{i}", f"{value:.1f}")
    doc.recompute()
    return sheet


def last_columns(report=None, standard_measures=None):
    """The columns after the foot's, from a CustomLast's report (and a StandardLast's
    measures when there is no report yet): allowance, target, standard last, custom last,
    custom minus target.  The allowance is the target minus the foot, as the shoe type's
    rules made it (FIELD.md)."""
    rep = report or {}
    foot = _numbers(rep.get("foot"))
    targets = _numbers(rep.get("targets"))
    std = _numbers(rep.get("standard_last_measures")) or _numbers(standard_measures)
    last = _numbers(rep.get("last"))
    cols = []
    if targets:
        cols.append(("Allowance", {k: v - foot[k] for k, v in targets.items() if k in foot}))
        cols.append(("Target", targets))
    if std:
        cols.append(("Standard last", std))
    if last:
        cols.append(("Custom last", last))
        if targets:
            cols.append(("Custom - target", {k: last[k] - v for k, v in targets.items() if k in last}))
    return cols
