//! `ecocam`: energy-optimal motion laws for servo-driven mechanisms. The
//! command line is in `cli`; everything it runs is the library's.

mod cli;

use clap::Parser;
use cli::out::{diag, stdout};

fn main() {
    // Die of SIGPIPE like other Unix tools instead of failing a write.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = match cli::args::Cli::try_parse() {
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
