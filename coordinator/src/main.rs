//! `wvbi`: the command line of the wind–vehicle–bridge interaction campaign system. Its commands live
//! in `cli/`, one module each; this file only starts them.

mod cli;

fn main() {
    // The local worker of `wvbi run` frees wind records: give them back to the OS (see wvbi_malloc).
    wvbi_malloc::keep_large_blocks_mapped();
    cli::main();
}
