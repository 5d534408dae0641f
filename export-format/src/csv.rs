//! Tidy CSV as every export writes it: RFC 4180 quoting by the `csv` crate, `\r\n` line
//! ends, and cells a spreadsheet would run as a formula neutralised.

/// A cell as it is written: one a spreadsheet would read as a formula (OWASP's rule: it
/// begins with `=`, `+`, `-`, `@`, a tab or a carriage return) gets a leading `'`, so a
/// researcher who opens the file runs nothing a trainee typed. A plain number (`-3.5`,
/// `+1e3`) is data and is left as it is.
pub fn neutralised(v: &str) -> std::borrow::Cow<'_, str> {
    let formula = v.starts_with(['=', '+', '-', '@', '\t', '\r']) && v.parse::<f64>().is_err();
    if formula {
        std::borrow::Cow::Owned(format!("'{v}"))
    } else {
        std::borrow::Cow::Borrowed(v)
    }
}

/// Appends one CSV field, quoted by the `csv` crate (RFC 4180) and neutralised.
#[cfg(test)]
fn csv_field(out: &mut String, v: Option<&str>) {
    write_record(out, [v], false);
}

/// Appends one CSV record and its line end (`\r\n`).
pub fn csv_record<'a>(out: &mut String, fields: impl IntoIterator<Item = Option<&'a str>>) {
    write_record(out, fields, true);
}

fn write_record<'a>(
    out: &mut String,
    fields: impl IntoIterator<Item = Option<&'a str>>,
    line_end: bool,
) {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::CRLF)
        .quote_style(csv::QuoteStyle::Necessary)
        .buffer_capacity(512)
        .from_writer(Vec::with_capacity(256));
    let cells: Vec<std::borrow::Cow<'_, str>> = fields
        .into_iter()
        .map(|f| f.map_or(std::borrow::Cow::Borrowed(""), neutralised))
        .collect();
    // A lone empty field is written `""` by the crate (so the line is not blank); a record
    // of one missing value stays empty, as the hand-written exports always had it.
    let written = if cells.len() == 1 && cells[0].is_empty() {
        Ok(if line_end {
            b"\r\n".to_vec()
        } else {
            Vec::new()
        })
    } else {
        w.write_record(cells.iter().map(|c| c.as_bytes()))
            .and_then(|()| w.into_inner().map_err(|e| e.into_error().into()))
            .map(|mut bytes| {
                if !line_end {
                    bytes.truncate(bytes.len().saturating_sub(2));
                }
                bytes
            })
    };
    // Every cell is UTF-8 text and the writer is memory: neither can fail.
    match written.map(String::from_utf8) {
        Ok(Ok(text)) => out.push_str(&text),
        _ => debug_assert!(false, "a CSV record could not be written into memory"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_quotes_what_needs_it() {
        let mut s = String::new();
        csv_record(
            &mut s,
            [
                Some("a"),
                None,
                Some("b,c"),
                Some("say \"hi\""),
                Some("x\ny"),
            ],
        );
        assert_eq!(s, "a,,\"b,c\",\"say \"\"hi\"\"\",\"x\ny\"\r\n");
    }

    fn cell(v: &str) -> String {
        let mut s = String::new();
        csv_field(&mut s, Some(v));
        s
    }

    #[test]
    fn cells_a_spreadsheet_would_run_are_neutralised() {
        for (v, written) in [
            (
                "=HYPERLINK(\"http://x\")",
                "\"'=HYPERLINK(\"\"http://x\"\")\"",
            ),
            ("+cmd|' /C calc'!A0", "'+cmd|' /C calc'!A0"),
            ("-2+3", "'-2+3"),
            ("@SUM(A1)", "'@SUM(A1)"),
            ("\t=1", "'\t=1"),
            ("\r=1", "\"'\r=1\""),
        ] {
            assert_eq!(cell(v), written, "{v:?}");
        }
    }

    #[test]
    fn numbers_and_plain_text_are_left_as_they_are() {
        for v in ["-3.5", "+1e3", "-0", "12", "clonus", "a-b", "x=y"] {
            assert_eq!(cell(v), v);
        }
    }
}
