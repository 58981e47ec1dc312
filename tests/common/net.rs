//! Raw TCP reads for the tests of how the server closes connections.

use std::io::Read as _;
use std::net::TcpStream;

/// Reads what the server sends until it closes the connection (or the
/// socket's read timeout passes), and whether it closed it. A server that
/// closes with bytes of ours still unread in its socket sends a reset, not
/// a FIN, after whatever it answered (hyper does so when a head is refused
/// or times out mid-way, now and then on a loaded machine), so a reset
/// counts as closed. What reached this socket before the reset is read all
/// the same; what was still in the server's send buffer is lost, which
/// for the small answers these tests look for is nothing, and every
/// caller checks the answer it needs. The error is the read's otherwise:
/// a timeout means still open.
pub fn read_until_closed(sock: &mut TcpStream) -> (Vec<u8>, std::io::Result<()>) {
    let mut answer = Vec::new();
    let closed = match sock.read_to_end(&mut answer) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => Ok(()),
        Err(e) => Err(e),
    };
    (answer, closed)
}
