//! `ecocam`: energy-optimal motion laws for servo-driven mechanisms. The
//! command line is in `cli`; everything it runs is the library's.

mod cli;

use cli::out::{diag, stdout};

fn main() {
    // Die of SIGPIPE like other Unix tools instead of failing a write.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // A closed standard output (`>&-`) would swallow the report: the Rust
    // runtime reopens a closed fd 1 as /dev/null, read-write, before `main`.
    // That is what it finds (a shell's `> /dev/null` opens it write-only).
    #[cfg(unix)]
    if stdout_was_closed() {
        diag!("ecocam: i/o error: standard output is closed; the report would be lost (redirect it to a file or /dev/null instead)");
        std::process::exit(1);
    }
    // Negative numbers are values (`--rpm -500` is refused by the rule of
    // `--rpm`, not taken for a flag).
    let cmd = <cli::args::Cli as clap::CommandFactory>::command()
        .allow_negative_numbers(true)
        .mut_subcommands(|s| s.allow_negative_numbers(true));
    let cli = match cmd.try_get_matches().and_then(|m| <cli::args::Cli as clap::FromArgMatches>::from_arg_matches(&m)) {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            let text = e.render().to_string();
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand)
            {
                // Help asked for goes to standard output; a failed write is an error.
                if let Err(w) = stdout(&text) {
                    diag!("ecocam: {w}");
                    std::process::exit(w.exit_code());
                }
                let code = if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand { 2 } else { 0 };
                std::process::exit(code);
            }
            diag!("{}", text.trim_end());
            std::process::exit(2);
        }
    };
    if let Err(e) = cli::run(&cli) {
        diag!("ecocam: {e}");
        std::process::exit(e.exit_code());
    }
}

/// Standard output is the /dev/null the runtime opened read-write in place
/// of a closed fd 1.
#[cfg(unix)]
fn stdout_was_closed() -> bool {
    use std::os::unix::fs::MetadataExt;
    let flags = unsafe { libc::fcntl(1, libc::F_GETFL) };
    if flags == -1 {
        return true;
    }
    if flags & libc::O_ACCMODE != libc::O_RDWR {
        return false;
    }
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    if unsafe { libc::fstat(1, &mut st) } != 0 {
        return true;
    }
    std::fs::metadata("/dev/null").is_ok_and(|n| n.rdev() == st.st_rdev && (st.st_mode & libc::S_IFMT) == libc::S_IFCHR)
}
