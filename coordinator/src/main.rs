//! `wvbi`: the command line of the wind–vehicle–bridge interaction campaign system. Its commands live
//! in `cli/`, one module each; this file only starts them.

mod cli;

fn main() {
    cli::main();
}
