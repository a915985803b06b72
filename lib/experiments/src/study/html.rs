//! The study report as one self-contained HTML page (`report.html`): the tables of `report.md`
//! as `<table>` elements, the plots and example scenes embedded as `data:` PNGs, the notes, inline
//! CSS and a few lines of inline script. Nothing is fetched: the page carries a
//! Content-Security-Policy that lets it load nothing but its own inline style, script and
//! `data:` images, so it opens from disk with no server and no network.
//!
//! When the page has loaded, the script writes on `<body>` how many of its images decoded
//! (`data-images-decoded`, of `data-images-total`), so a headless browser's DOM dump tells
//! whether every image is intact.

use crate::study::table::Table;

/// The page's Content-Security-Policy: nothing from anywhere but the page itself.
pub const CONTENT_SECURITY_POLICY: &str =
    "default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'";

const STYLE: &str = "
body { margin: 0; background: #f6f6f4; color: #1a1a1a;
  font: 15px/1.45 system-ui, -apple-system, 'Segoe UI', Roboto, 'DejaVu Sans', sans-serif; }
main { max-width: 1180px; margin: 0 auto; padding: 24px 32px 48px; background: #fff; }
h1 { font-size: 1.7em; margin: 0.2em 0 0.6em; }
h2 { font-size: 1.3em; margin: 1.6em 0 0.5em; border-bottom: 1px solid #ddd; }
h3 { font-size: 1.1em; margin: 1.4em 0 0.4em; }
h4 { font-size: 1em; margin: 1.2em 0 0.4em; }
p.meta { color: #444; }
code { font: 0.92em ui-monospace, 'DejaVu Sans Mono', monospace; background: #f1f1ef;
  padding: 0 3px; border-radius: 3px; }
table { border-collapse: collapse; margin: 0.6em 0; font-variant-numeric: tabular-nums; }
.wide { overflow-x: auto; }
th, td { border: 1px solid #d4d4d4; padding: 4px 9px; text-align: right; white-space: nowrap;
  vertical-align: top; }
thead th { background: #ecefe9; text-align: center; white-space: normal; }
tbody th { text-align: left; font-weight: normal; white-space: normal; min-width: 12em;
  max-width: 24em; }
tbody tr:nth-child(even) { background: #fafaf8; }
tr.baseline th { font-weight: bold; }
.gain { display: block; font-size: 0.86em; color: #1b6b2a; }
.gain.worse { color: #a3261a; }
.gain.noise { color: #888; }
p.footnote { color: #666; font-size: 0.88em; margin-top: 0.2em; }
figure { margin: 0.8em 0; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.88em; margin-top: 0.3em; }
.scenes { display: flex; flex-wrap: wrap; gap: 16px; }
.scenes figure { flex: 1 1 420px; max-width: 560px; }
ul.notes { color: #333; }
nav a { margin-right: 1em; }
";

/// Counts the images that decoded once everything has loaded and writes the count on `<body>`.
const SCRIPT: &str = "window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; }
  }
  document.body.setAttribute('data-images-total', String(imgs.length));
  document.body.setAttribute('data-images-decoded', String(ok));
});";

/// `text` with `&`, `<`, `>`, `\"` and `'` escaped, for element content and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Markdown-ish inline text as HTML: escaped, with `` `code` `` spans as `<code>` (an unpaired
/// backtick stays a backtick).
pub fn inline(text: &str) -> String {
    let parts: Vec<&str> = text.split('`').collect();
    let mut out = String::new();
    let paired = parts.len() % 2 == 1;
    for (i, part) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        if i % 2 == 1 && (paired || !last) {
            out += &format!("<code>{}</code>", escape(part));
        } else {
            if i % 2 == 1 {
                out.push('`');
            }
            out += &escape(part);
        }
    }
    out
}

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (k, shift) in [18u32, 12, 6, 0].into_iter().enumerate() {
            if k <= chunk.len() {
                out.push(char::from(ALPHABET[((n >> shift) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// A PNG as a `data:` URI.
pub fn png_data_uri(png: &[u8]) -> String {
    format!("data:image/png;base64,{}", base64(png))
}

/// A figure holding an embedded PNG with a caption (`alt` is the image's alternative text).
pub fn figure(png: &[u8], alt: &str, caption: &str) -> String {
    format!(
        "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>\n",
        png_data_uri(png),
        escape(alt),
        inline(caption)
    )
}

/// A table as HTML: the same cells as [`Table::markdown`] (mean ± std, the gain over the
/// baseline row, `~noise`), the gains coloured by sign, the baseline row's name in bold, and the
/// same footnote.
pub fn table(t: &Table) -> String {
    let mut s = String::from("<div class=\"wide\"><table>\n<thead><tr><th></th>");
    for c in &t.columns {
        s += &format!("<th scope=\"col\">{}</th>", escape(c));
    }
    s += "</tr></thead>\n<tbody>\n";
    for (ri, name) in t.rows.iter().enumerate() {
        let class = if Some(ri) == t.baseline {
            " class=\"baseline\""
        } else {
            ""
        };
        s += &format!("<tr{class}><th scope=\"row\">{}</th>", inline(name));
        for ci in 0..t.columns.len() {
            s += "<td>";
            if let Some((value, gain)) = t.cell_text(ri, ci) {
                s += &escape(&value);
                if let Some(g) = gain {
                    let kind = if g.contains("~noise") {
                        " noise"
                    } else if g.starts_with("(-") {
                        " worse"
                    } else {
                        ""
                    };
                    s += &format!(" <span class=\"gain{kind}\">{}</span>", escape(&g));
                }
            }
            s += "</td>";
        }
        s += "</tr>\n";
    }
    s += "</tbody>\n</table></div>\n";
    s += &format!("<p class=\"footnote\">{}</p>\n", inline(&t.footnote()));
    s
}

/// A whole page: `body` (HTML) inside `<main>`, the style, the policy and the image-counting
/// script.
pub fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta http-equiv=\"Content-Security-Policy\" content=\"{CONTENT_SECURITY_POLICY}\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<main>\n{body}</main>\n\
         <script>\n{SCRIPT}\n</script>\n</body>\n</html>\n",
        escape(title)
    )
}

/// What [`page`] put inside `<main>`, or `None` if `html` is not such a page.
pub fn main_content(html: &str) -> Option<&str> {
    let start = html.find("<main>\n")? + "<main>\n".len();
    let end = html.rfind("</main>")?;
    html.get(start..end)
}

/// A study page's content as a section of a suite page: headings one level down (the suite's
/// title is the `<h1>`) and a link to the study's own page after its heading.
pub fn nested(content: &str, link: &str, link_text: &str) -> String {
    let mut out = content.to_string();
    for level in (1..=4).rev() {
        out = out
            .replace(&format!("<h{level}"), &format!("<h{}", level + 1))
            .replace(&format!("</h{level}>"), &format!("</h{}>", level + 1));
    }
    let nav = format!(
        "<nav><a href=\"{}\">{}</a></nav>\n",
        escape(link),
        escape(link_text)
    );
    let at = out.find("</h2>\n").map_or(0, |i| i + "</h2>\n".len());
    out.insert_str(at, &nav);
    format!("<section class=\"study\">\n{out}</section>\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::table::Better;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (plain, encoded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), encoded, "{plain:?}");
        }
        assert_eq!(base64(&[0xff, 0xfe, 0xfd]), "//79");
    }

    #[test]
    fn inline_escapes_and_keeps_code_spans() {
        assert_eq!(
            inline("from `a<b>` & 'c'"),
            "from <code>a&lt;b&gt;</code> &amp; &#39;c&#39;"
        );
        assert_eq!(inline("one ` tick"), "one ` tick");
    }

    #[test]
    fn table_shows_the_markdown_numbers() {
        let mut t = Table::new(
            "t <x>",
            &[("minADE", Better::Lower), ("MR", Better::Lower)],
            Some(0),
        );
        for v in [2.0, 2.2, 1.8] {
            t.push("scratch", &[v, 0.5]);
        }
        for v in [1.0, 1.1, 0.9] {
            t.push("ppt", &[v, 0.6]);
        }
        let md = t.markdown();
        let html = table(&t);
        assert!(md.contains("| ppt | 1.000 ± 0.100 (+50.0%) | 0.600 ± 0.000 (-20.0%) |"));
        assert!(
            html.contains(
                "<tr><th scope=\"row\">ppt</th><td>1.000 ± 0.100 <span class=\"gain\">(+50.0%)</span></td>\
                 <td>0.600 ± 0.000 <span class=\"gain worse\">(-20.0%)</span></td></tr>"
            ),
            "{html}"
        );
        assert!(html.contains(
            "<tr class=\"baseline\"><th scope=\"row\">scratch</th><td>2.000 ± 0.200</td>"
        ));
        assert!(html.contains("<th scope=\"col\">minADE</th>"));
        assert!(html.contains("relative to <code>scratch</code>"), "{html}");
    }

    #[test]
    fn page_round_trips_its_content_and_nests_one_level_down() {
        let body = "<h1>Study</h1>\n<h3>T</h3>\n<p>x</p>\n";
        let p = page("A & B", body);
        assert!(p.contains("<title>A &amp; B</title>"));
        for url in ["http:", "https:", "//"] {
            assert!(!p.contains(url), "{url} in {p}");
        }
        assert_eq!(main_content(&p), Some(body));
        assert_eq!(
            nested(body, "quality/report.html", "report"),
            "<section class=\"study\">\n<h2>Study</h2>\n<nav><a href=\"quality/report.html\">report</a></nav>\n\
             <h4>T</h4>\n<p>x</p>\n</section>\n"
        );
    }
}
