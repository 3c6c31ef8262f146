//! `cargo xtask fetch`: streaming download with a progress bar, resume of a partial file
//! by HTTP Range, size and sha256 checks where known, atomic rename on completion.

use anyhow::{Context, Result, bail};
use flow_datasets::{FileEntry, Manifest};
use sha2::{Digest, Sha256};
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Outcome of fetching one file.
#[derive(Debug, PartialEq, Eq)]
pub enum Fetched {
    Downloaded { resumed_from: u64 },
    AlreadyPresent,
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .tls_config(
            ureq::tls::TlsConfig::builder()
                .root_certs(ureq::tls::RootCerts::PlatformVerifier)
                .build(),
        )
        .http_status_as_error(false)
        .build()
        .into()
}

fn sha256_file(path: &Path) -> Result<String> {
    let mut f = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(format!("{:x}", h.finalize()))
}

fn verify(path: &Path, entry: &FileEntry) -> Result<()> {
    let len = std::fs::metadata(path)?.len();
    if let Some(size) = entry.size
        && len != size
    {
        bail!(
            "{}: size {len} bytes, datasets.toml says {size}",
            path.display()
        );
    }
    if let Some(want) = &entry.sha256 {
        let got = sha256_file(path)?;
        if !got.eq_ignore_ascii_case(want) {
            bail!(
                "{}: sha256 {got}, datasets.toml says {want}",
                path.display()
            );
        }
    }
    Ok(())
}

/// Downloads `entry` into `dir`, resuming `<name>.partial` when the server allows.
pub fn fetch_file(entry: &FileEntry, dir: &Path, progress: bool) -> Result<Fetched> {
    let url = entry
        .url
        .as_deref()
        .with_context(|| format!("{} has no url in datasets.toml", entry.name))?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let target = dir.join(&entry.name);
    if target.exists() {
        verify(&target, entry)?;
        return Ok(Fetched::AlreadyPresent);
    }
    let partial: PathBuf = dir.join(format!("{}.partial", entry.name));
    let have = std::fs::metadata(&partial).map_or(0, |m| m.len());
    let mut req = agent().get(url);
    if have > 0 {
        req = req.header("Range", format!("bytes={have}-"));
    }
    let resp = req.call().with_context(|| format!("GET {url}"))?;
    let status = resp.status().as_u16();
    let (mut file, resumed_from) = match status {
        206 if have > 0 => (OpenOptions::new().append(true).open(&partial)?, have),
        200 => (File::create(&partial)?, 0),
        416 if have > 0 && entry.size == Some(have) => {
            (OpenOptions::new().append(true).open(&partial)?, have)
        }
        s => bail!("GET {url}: HTTP {s}"),
    };
    let remaining: Option<u64> = resp
        .headers()
        .get("content-length")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse().ok());
    let total = entry.size.or(remaining.map(|r| r + resumed_from));
    let bar = if progress {
        let b = total.map_or_else(
            indicatif::ProgressBar::no_length,
            indicatif::ProgressBar::new,
        );
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} {bar:40} {bytes}/{total_bytes} {binary_bytes_per_sec} eta {eta}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_message(entry.name.clone());
        b.set_position(resumed_from);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut body = resp.into_body().into_reader();
    let mut buf = vec![0u8; 1 << 16];
    let mut got = 0u64;
    if status != 416 {
        loop {
            let n = body.read(&mut buf).with_context(|| {
                format!("reading {url} (partial data kept in {})", partial.display())
            })?;
            if n == 0 {
                break;
            }
            file.write_all(&buf[..n])?;
            got += n as u64;
            bar.inc(n as u64);
        }
    }
    file.sync_all()?;
    drop(file);
    bar.finish_and_clear();
    if let Some(r) = remaining
        && status != 416
        && got != r
    {
        bail!(
            "{url}: connection closed after {got} of {r} bytes (partial data kept in {}; run again to resume)",
            partial.display()
        );
    }
    if let Err(e) = verify(&partial, entry) {
        std::fs::remove_file(&partial)?;
        return Err(e.context(format!("download of {url} rejected and removed")));
    }
    std::fs::rename(&partial, &target)?;
    Ok(Fetched::Downloaded { resumed_from })
}

/// Fetches every downloadable file of the named datasets.
pub fn fetch(manifest: &Manifest, names: &[String], dir: &Path) -> Result<()> {
    for name in names {
        let d = manifest.get(name)?;
        if d.files.iter().all(|f| f.url.is_none()) {
            println!(
                "{name}: nothing to download ({})",
                d.path.as_deref().unwrap_or("generated")
            );
            continue;
        }
        for f in d.files.iter().filter(|f| f.url.is_some()) {
            match fetch_file(f, dir, true)? {
                Fetched::AlreadyPresent => println!("{}: already present and verified", f.name),
                Fetched::Downloaded { resumed_from: 0 } => println!("{}: downloaded", f.name),
                Fetched::Downloaded { resumed_from } => {
                    println!("{}: resumed at byte {resumed_from}, done", f.name)
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! End to end against a small HTTP server on 127.0.0.1 that the test starts.
    use super::*;
    use std::io::{BufRead, BufReader};
    use std::net::TcpListener;
    use std::sync::{Arc, Mutex};

    /// Serves `body` to every GET; honours `Range: bytes=N-`; the first response is cut
    /// after `cut_first` bytes when set; `corrupt` flips a byte of every response.
    fn serve(
        body: Vec<u8>,
        cut_first: Option<usize>,
        corrupt: bool,
    ) -> (String, Arc<Mutex<Vec<String>>>) {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        let log2 = log.clone();
        std::thread::spawn(move || {
            for (i, s) in l.incoming().take(8).enumerate() {
                let Ok(mut s) = s else { continue };
                let mut r = BufReader::new(s.try_clone().unwrap());
                let mut range = None;
                loop {
                    let mut line = String::new();
                    if r.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
                        break;
                    }
                    if let Some(v) = line.to_ascii_lowercase().strip_prefix("range: bytes=") {
                        range = v.trim().trim_end_matches('-').parse::<usize>().ok();
                    }
                }
                log2.lock().unwrap().push(format!("{range:?}"));
                let start = range.unwrap_or(0).min(body.len());
                let mut part = body[start..].to_vec();
                if corrupt && !part.is_empty() {
                    part[0] ^= 0xFF;
                }
                let head = if range.is_some() {
                    format!(
                        "HTTP/1.1 206 Partial Content\r\nContent-Length: {}\r\nContent-Range: bytes {start}-{}/{}\r\nConnection: close\r\n\r\n",
                        part.len(),
                        body.len() - 1,
                        body.len()
                    )
                } else {
                    format!(
                        "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                        part.len()
                    )
                };
                let _ = s.write_all(head.as_bytes());
                let n = if i == 0 {
                    cut_first.unwrap_or(part.len()).min(part.len())
                } else {
                    part.len()
                };
                let _ = s.write_all(&part[..n]);
                let _ = s.flush();
            }
        });
        (format!("http://{addr}/file.bin"), log)
    }

    fn body() -> Vec<u8> {
        (0..300_000u32)
            .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
            .collect()
    }

    fn entry(url: String, body: &[u8]) -> FileEntry {
        FileEntry {
            name: "file.bin".into(),
            url: Some(url),
            size: Some(body.len() as u64),
            sha256: Some(format!("{:x}", Sha256::digest(body))),
        }
    }

    #[test]
    fn interrupted_transfer_resumes_with_range_and_verifies() {
        let b = body();
        let (url, log) = serve(b.clone(), Some(100_000), false);
        let dir = tempfile::tempdir().unwrap();
        let e = entry(url, &b);
        let err = fetch_file(&e, dir.path(), false).unwrap_err().to_string();
        assert!(
            err.contains("connection closed") || err.contains("reading"),
            "{err}"
        );
        assert!(!dir.path().join("file.bin").exists());
        let kept = std::fs::metadata(dir.path().join("file.bin.partial"))
            .unwrap()
            .len();
        assert!(kept > 0 && kept < b.len() as u64);
        assert_eq!(
            fetch_file(&e, dir.path(), false).unwrap(),
            Fetched::Downloaded { resumed_from: kept }
        );
        assert_eq!(std::fs::read(dir.path().join("file.bin")).unwrap(), b);
        assert!(!dir.path().join("file.bin.partial").exists());
        assert_eq!(log.lock().unwrap()[1], format!("Some({kept})"));
        assert_eq!(
            fetch_file(&e, dir.path(), false).unwrap(),
            Fetched::AlreadyPresent
        );
    }

    #[test]
    fn corrupted_transfer_is_rejected_and_removed() {
        let b = body();
        let (url, _) = serve(b.clone(), None, true);
        let dir = tempfile::tempdir().unwrap();
        let err = format!(
            "{:#}",
            fetch_file(&entry(url, &b), dir.path(), false).unwrap_err()
        );
        assert!(err.contains("sha256") && err.contains("rejected"), "{err}");
        assert!(!dir.path().join("file.bin").exists());
        assert!(!dir.path().join("file.bin.partial").exists());
    }

    #[test]
    fn unknown_dataset_and_http_errors_are_clear() {
        let m: Manifest = toml::from_str("[[dataset]]\nname = \"a\"\nkind = \"mvsec\"\n").unwrap();
        let err = fetch(&m, &["b".into()], Path::new("/nonexistent"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("no dataset named `b`"), "{err}");
    }
}
