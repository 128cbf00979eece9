//! From the library's names to the command line's: library errors name settings by
//! their field names, the CLI shows the flag that sets them.

/// The flag of a library setting: `batch_size` is `--batch-size`, `bias.every` is
/// `--bias-every`.
pub fn flag(field: &str) -> String {
    format!("--{}", field.replace(['_', '.'], "-"))
}

/// A library error whose message starts with the name of the setting `field`, with that
/// name replaced by its flag: the library names values, the command line its flags.
pub fn with_flag(field: Option<&str>, error: impl std::fmt::Display) -> anyhow::Error {
    let message = error.to_string();
    match field.and_then(|f| Some((f, message.strip_prefix(f)?))) {
        Some((f, rest)) => anyhow::anyhow!("{}{rest}", flag(f)),
        None => anyhow::anyhow!(message),
    }
}
