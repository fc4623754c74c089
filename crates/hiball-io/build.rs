//! Compiles `proto/hiball/recording.proto` (the schema of a recording's own channels) with
//! protox (a protobuf compiler in Rust, so no `protoc` is needed) into the Rust types (prost) and
//! the FileDescriptorSet that each MCAP Schema record carries.

fn main() {
    println!("cargo:rerun-if-changed=proto/hiball/recording.proto");
    let fds = protox::compile(["hiball/recording.proto"], ["proto"]).expect("proto/hiball/recording.proto compiles");
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR"));
    std::fs::write(out.join("recording_descriptor.bin"), prost::Message::encode_to_vec(&fds)).expect("descriptor written");
    prost_build::Config::new().compile_fds(fds).expect("prost generates the types");
}
