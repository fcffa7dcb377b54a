# SPDX-License-Identifier: LGPL-2.1-or-later
"""The summary of a batch run: ``OUTDIR/summary.csv`` and ``OUTDIR/index.html``.

One row per model (stresses MPa, material g, time s). The page is one self-contained file (no
network): a table that sorts by any column on a click of its header (numbers as numbers) with a
thumbnail of each model's stress picture (``<name>/thumb.png``, the report's max-over-cases
picture). ``index.html#sort=COLUMN`` (``#sort=-COLUMN`` descending) sorts on load through the
same click handler (empty cells stay last), and ``<body data-thumbs-loaded=N>`` counts the
pictures that loaded.
"""

import csv
import html
import io
import os

from stressrelief.core.batch_worker import write_atomic

#: (key, header) of summary.csv and the page, in order
COLUMNS = (
    ("name", "model"), ("status", "status"), ("verdict", "verdict"),
    ("max_stress_mpa", "max von Mises (MPa)"), ("critical_stress_mpa", "σc (MPa)"),
    ("max_stress_ratio", "max / σc"), ("failing_case", "failing case"),
    ("worst_case", "worst case"), ("corrections", "corrections"),
    ("max_stress_before_mpa", "max before correction (MPa)"),
    ("material_before_g", "material before (g)"), ("material_after_g", "material after (g)"),
    ("mesh_tets", "mesh tets"), ("mesh_dofs", "mesh dofs"), ("time_s", "time (s)"),
    ("scale", "scale"), ("material", "material"), ("mode", "mode"), ("file", "file"),
    ("error", "error"), ("thumbnail", "thumbnail"),
)
NUMERIC = {"max_stress_mpa", "critical_stress_mpa", "max_stress_ratio", "max_stress_before_mpa",
           "material_before_g", "material_after_g", "mesh_tets", "mesh_dofs", "time_s", "scale"}


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
    return str(v)


def summary_csv(rows):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([k for k, _ in COLUMNS])
    for row in rows:  # loop over models
        w.writerow([_csv_value(row.get(k)) for k, _ in COLUMNS])
    return buf.getvalue()


def read_summary_csv(path):
    """summary.csv -> list of dicts, numeric columns as float (empty -> None)."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        for k in NUMERIC:
            row[k] = float(row[k]) if row.get(k) not in (None, "") else None
    return rows


def _cell(key, v):
    if v is None or v == "":
        return '<td data-v=""></td>'
    if key == "thumbnail":
        src = html.escape(str(v))
        return f'<td data-v=""><a href="{src}"><img src="{src}" alt="stress picture"></a></td>'
    if key in NUMERIC and isinstance(v, int | float):
        shown = f"{v:.4g}" if isinstance(v, float) else str(v)
        return f'<td class="num" data-v="{v!r}">{shown}</td>'
    if key == "name":
        text = html.escape(str(v))
        return f'<td data-v="{text}"><a href="{text}/">{text}</a></td>'
    text = html.escape(str(v))
    return f'<td data-v="{text}">{text}</td>'


PAGE_STYLE = """
body{font:14px sans-serif;margin:1em}table{border-collapse:collapse}
th,td{border:1px solid #bbb;padding:3px 6px;vertical-align:middle}
th{background:#eee;cursor:pointer;position:sticky;top:0}th.asc:after{content:" \\25B2"}
th.desc:after{content:" \\25BC"}td.num{text-align:right;font-variant-numeric:tabular-nums}
tr.failed td{background:#fdd}tr.bad td{background:#ffe9c6}img{width:100px;display:block}
"""
PAGE_SCRIPT = """
(function(){
  var table=document.getElementById('summary'), body=table.tBodies[0];
  function key(td,num){var v=td.getAttribute('data-v');
    return num?parseFloat(v):v.toLowerCase();}
  Array.prototype.forEach.call(table.tHead.rows[0].cells,function(th,col){
    th.addEventListener('click',function(){
      var num=th.getAttribute('data-num')==='1', desc=th.classList.contains('asc');
      Array.prototype.forEach.call(table.tHead.rows[0].cells,function(h){h.className='';});
      th.className=desc?'desc':'asc';
      var rows=Array.prototype.slice.call(body.rows);
      rows.sort(function(a,b){var p=a.cells[col],q=b.cells[col];
        var ep=p.getAttribute('data-v')==='',eq=q.getAttribute('data-v')==='';
        if(ep||eq){return ep===eq?0:(ep?1:-1);}  /* empty cells last either way */
        var x=key(p,num),y=key(q,num),c=x<y?-1:(x>y?1:0); return desc?-c:c;});
      rows.forEach(function(r){body.appendChild(r);});
    });
  });
  var m=/sort=(-?)([a-z_]+)/.exec(location.hash);
  if(m){var th=document.querySelector('th[data-key="'+m[2]+'"]');
    if(th){th.click(); if(m[1]==='-'){th.click();}}}
  window.addEventListener('load',function(){
    var ok=0; Array.prototype.forEach.call(document.images,function(i){
      if(i.complete&&i.naturalWidth>0){ok++;}});
    document.body.setAttribute('data-thumbs-loaded',String(ok));
  });
})();
"""


def summary_html(rows, title="Stress Relief batch"):
    n_ok = sum(r.get("status") == "ok" for r in rows)
    n_bad = sum(r.get("status") == "ok" and r.get("verdict") in ("NOT printable",
                                                                  "still NOT printable")
                for r in rows)
    n_failed = sum(r.get("status") == "failed" for r in rows)
    head = "".join(f'<th data-key="{k}" data-num="{int(k in NUMERIC)}">{html.escape(h)}</th>'
                   for k, h in COLUMNS)
    body = []
    for row in rows:  # loop over models
        cls = ("failed" if row.get("status") == "failed" else
               "bad" if row.get("verdict") in ("NOT printable", "still NOT printable") else "")
        body.append(f'<tr class="{cls}">' + "".join(_cell(k, row.get(k)) for k, _ in COLUMNS)
                    + "</tr>")
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{PAGE_STYLE}</style></head><body>"
            f"<h1>{html.escape(title)}</h1><p>{len(rows)} models: {n_ok} analysed "
            f"({n_bad} not printable), {n_failed} failed. Click a column header to sort; "
            "<a href=\"summary.csv\">summary.csv</a>.</p>"
            f'<table id="summary"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}'
            f"</tbody></table><script>{PAGE_SCRIPT}</script></body></html>\n")


def write_summary(outdir, rows):
    """Write summary.csv and index.html (each to a temporary name, then renamed)."""
    write_atomic(os.path.join(outdir, "summary.csv"), summary_csv(rows))
    write_atomic(os.path.join(outdir, "index.html"), summary_html(rows))
    return os.path.join(outdir, "summary.csv"), os.path.join(outdir, "index.html")
