//! Compiles `wvbi.proto` without `protoc`: `protox` (a pure-Rust protobuf compiler) parses it into a
//! `FileDescriptorSet`, which is written to `OUT_DIR` for gRPC server reflection and handed to
//! `tonic-prost-build` to generate the messages and the client and server code.

use std::env;
use std::error::Error;
use std::fs;
use std::path::PathBuf;

/// The contract's files, relative to this crate's directory (the include root).
const PROTOS: &[&str] = &["wvbi.proto"];

/// Name of the encoded `FileDescriptorSet` in `OUT_DIR`; `src/lib.rs` includes it.
const DESCRIPTOR_SET: &str = "wvbi_descriptor.bin";

fn main() -> Result<(), Box<dyn Error>> {
    let crate_dir =
        PathBuf::from(env::var_os("CARGO_MANIFEST_DIR").ok_or("CARGO_MANIFEST_DIR unset")?);
    let out_dir = PathBuf::from(env::var_os("OUT_DIR").ok_or("OUT_DIR unset")?);

    // Emitted before compiling, so that fixing a broken file re-runs this script.
    println!("cargo:rerun-if-changed=build.rs");
    for proto in PROTOS {
        println!("cargo:rerun-if-changed={}", crate_dir.join(proto).display());
    }

    let mut compiler = protox::Compiler::new([&crate_dir])?;
    // Source info keeps the .proto comments: prost turns them into rustdoc, and reflection clients
    // (grpcurl describe) show them. Imports make the set self-contained for reflection.
    compiler.include_source_info(true).include_imports(true);
    if let Err(e) = compiler.open_files(PROTOS) {
        // protox errors are miette diagnostics; the Debug form names the file, line and column.
        eprintln!("error: cannot compile the gRPC contract: {e:?}");
        std::process::exit(1);
    }

    // Files reached through `import` (other than protox's built-in well-known types) also trigger
    // a rebuild when they change.
    for file in compiler.files().filter(|f| f.is_import()) {
        if let Some(path) = file.path() {
            println!("cargo:rerun-if-changed={}", path.display());
        }
    }

    fs::write(
        out_dir.join(DESCRIPTOR_SET),
        compiler.encode_file_descriptor_set(),
    )?;

    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds(compiler.file_descriptor_set())?;
    Ok(())
}
