fn main() -> std::process::ExitCode {
    // A build for x86-64-v3 (.cargo/config.toml) on a CPU without it would stop at its
    // first vector instruction with SIGILL; say why instead, before any runs.
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
        eprintln!(
            "error: this isph was built for x86-64-v3 (AVX2 and FMA), which this CPU lacks; \
             rebuild with RUSTFLAGS=\"-C target-cpu=x86-64\" cargo build --release"
        );
        return std::process::ExitCode::FAILURE;
    }
    isph::cli::run()
}
